"""gem_occ_node as a real process: params file, topics in, cloud + services out, save/load, reset, shutdown.

Everything goes over DDS on this host (test/conftest.py); the scene is the analytic box room of
``gem_occ_ros.ros.feed`` (walls, floor, ceiling and a furniture block with exact ground truth).
"""

from __future__ import annotations

import signal
import time

import numpy as np
import pytest

import msg_adapters as ma
from gem_occ_ros.config import MapperConfig
from gem_occ_ros.labels import STATE_FREE, STATE_OCCUPIED, STATE_UNKNOWN
from gem_occ_ros.ros.feed import BoxRoom

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROOM = BoxRoom(width=160, height=120)
N = 8


def probes(i: int):
    """Surface points seen by frame i (with their labels) and points half-way along the same rays."""
    return ROOM.seen_surface(i, N)


# The client publishes reliably; a reliable subscription recovers what a busy node or late discovery would lose.
RELIABLE = "reliable"
OUTSIDE = np.array([[6.5, 2.0, 1.3], [2.5, 5.5, 1.3], [-1.5, 2.0, 1.3], [2.5, 2.0, 3.8]])


def publish_sequence(client, *, tf: bool = False) -> None:
    if tf:
        client.publish_tf([("map", "odom", 0.0, np.eye(4))], static=True)
    for i in range(N):
        obs = ROOM.observation(i, N)
        if tf:
            client.publish_tf([("odom", "camera_optical", obs.stamp, obs.T_world_cam)])
        client.publish_frame(obs, pose=not tf)
        time.sleep(0.1)


def wait_integrated(client) -> None:
    """Every frame published arrives (reliable inputs), is synced and integrated, and none is dropped."""
    client.wait_for(lambda: client.diag("integrated") >= N, 60, what=f"{N} integrated frames")
    assert client.diag("received.camera/image") == N and client.diag("frames_synced") == N, client.diagnostics
    assert client.diag("dropped") == 0, client.diagnostics


def check_map(client) -> tuple[np.ndarray, np.ndarray]:
    """Query probes of two frames against ground truth; returns the (state, p_occ) answers for comparison."""
    surf, labels, free = probes(2)
    r = client.query_points(surf)
    assert r.success, r.message
    state, label = np.asarray(r.state), np.asarray(r.label)
    assert (state == STATE_OCCUPIED).mean() > 0.9
    assert (label[state == STATE_OCCUPIED] == labels[state == STATE_OCCUPIED]).mean() > 0.9
    rf = client.query_points(free)
    assert (np.asarray(rf.state) == STATE_FREE).mean() > 0.9
    ro = client.query_points(OUTSIDE)
    assert list(ro.state) == [STATE_UNKNOWN] * len(OUTSIDE)
    return state, np.asarray(r.p_occ)


def test_bad_parameter_stops_the_node_naming_it(start_node, write_params, tmp_path):
    cfg = MapperConfig()
    bad = write_params(tmp_path / "bad.yaml", cfg, node__queue_size=0)
    p = start_node(bad, name="bad")
    assert p.proc.wait(timeout=60) == 2
    assert "node.queue_size" in p.output()
    text = (tmp_path / "bad.yaml").read_text().replace("pose_source: topic", "pose_source: gps")
    text = text.replace("queue_size: 0", "queue_size: 4")
    (tmp_path / "bad2.yaml").write_text(text)
    p = start_node(tmp_path / "bad2.yaml", name="bad2")
    assert p.proc.wait(timeout=60) == 2
    assert "pose_source: 'gps' is not one of topic, odom, tf" in p.output()


def test_topic_mode_end_to_end_with_save_load_reset_and_autosave(start_node, client, write_params, tmp_path):
    params = write_params(
        tmp_path / "p.yaml",
        MapperConfig(),
        publish_rate=2.0,
        node__queue_size=50,  # this test checks the map, not the drop policy: keep every frame
        node__input_reliability=RELIABLE,
        node__autosave_on_shutdown=True,
        node__max_query_cells=100_000,
    )
    node = start_node(params)
    client.wait_for_node()
    # The topics appear once the node has warmed up and can read them: what is sent from then on is mapped.
    assert (
        "ready: 1 camera(s), topics /camera/image, /camera/camera_info, /camera/depth, /camera/semantic, /camera/pose ("
        in node.output()
    )
    publish_sequence(client)
    wait_integrated(client)

    # The latched cloud: contract fields, occupied voxels near the walls.
    client.wait_for(lambda: client.clouds and client.clouds[-1].width > 100, 20, what="an occupied_voxels cloud")
    cloud = client.clouds[-1]
    assert [f.name for f in cloud.fields] == ["x", "y", "z", "rgb", "label", "p_occ"]
    assert cloud.header.frame_id == "map"
    xyz, labels, p_occ = ma.pointcloud2_to_voxels(cloud)
    gt_state, gt_label = ROOM.ground_truth(xyz, margin=0.1)
    assert (gt_state == STATE_OCCUPIED).mean() > 0.9 and (p_occ > 0.5).all()
    assert (labels == gt_label).mean() > 0.8  # corners between two classes may go either way
    assert client.graphs and len(client.graphs[-1].submaps) >= 1

    state, p_occ_pts = check_map(client)

    # Box query: shape and flat index (i*ny + j)*nz + k as docs/interfaces.md, checked against point queries.
    # The box starts 5 cm outside the wall at x = 0, so the wall runs through its first layer of cells (a wall
    # on a cell face belongs to the cell on its solid side: docs/interfaces.md).
    lo, hi, res = np.array([-0.05, 0.0, 0.0]), np.array([4.95, 4.0, 2.6]), 0.2
    rb = client.query_box(lo, hi, res)
    assert rb.success, rb.message
    nx, ny, nz = (int(v) for v in rb.grid_shape)
    assert (nx, ny, nz) == (25, 20, 13)
    idx = np.array([[0, 10, 6], [12, 10, 6], [24, 3, 1], [7, 19, 12], [3, 10, 6]])
    centres = lo + (idx + 0.5) * res
    flat = (idx[:, 0] * ny + idx[:, 1]) * nz + idx[:, 2]
    rp = client.query_points(centres)
    # A 0.2 m cell that holds a wall is OCCUPIED even though its centre, 5 cm off the wall, is free space;
    # cells with no surface in them read as their centre does.
    box_state = np.asarray(rb.state)[flat]
    surface = ROOM.ground_truth(centres, margin=res / 2 + 1e-3)[0] == STATE_OCCUPIED
    assert surface[0] and box_state[0] == STATE_OCCUPIED  # the wall at x = 0
    np.testing.assert_array_equal(box_state[~surface], np.asarray(rp.state)[~surface])
    assert np.asarray(rb.state)[(12 * ny + 10) * nz + 6] == STATE_FREE  # the room centre
    # Refusals: too many cells, bad resolution, a frame without TF.
    big = client.query_box([0, 0, 0], [50, 40, 26], 0.01)
    assert not big.success and "exceeds the limit" in big.message
    zero = client.query_box([0, 0, 0], [1, 1, 1], 0.0)
    assert not zero.success and "resolution" in zero.message
    other = client.query_points(OUTSIDE, frame_id="base_link")
    assert not other.success and "not the map frame" in other.message

    # save, refuse a path outside map_dir, reset, load back, and a bad file keeps the map.
    assert client.save("runs/m1.gemocc").success
    assert (tmp_path / "maps" / "runs" / "m1.gemocc").is_file()
    outside = client.save("../escape.gemocc")
    assert not outside.success and "outside map_dir" in outside.message
    assert not client.save("/etc/passwd").success
    assert client.reset().success
    assert (np.asarray(client.query_points(probes(2)[0]).state) == STATE_UNKNOWN).all()
    assert client.load("runs/m1.gemocc").success
    np.testing.assert_array_equal(np.asarray(client.query_points(probes(2)[0]).state), state)
    (tmp_path / "maps" / "junk.gemocc").write_bytes(b"not a map" * 100)
    junk = client.load("junk.gemocc")
    assert not junk.success and "kept" in junk.message
    np.testing.assert_array_equal(np.asarray(client.query_points(probes(2)[0]).state), state)

    # SIGINT: clean exit, the map autosaved.
    assert node.stop(signal.SIGINT) == 0, node.output()[-2000:]
    assert (tmp_path / "maps" / "autosave.gemocc").is_file()
    assert "autosaved the map" in node.output()

    # A fresh node loads the saved map and answers the same.
    node2 = start_node(params, name="node2")
    client.wait_for_node()
    assert client.load("runs/m1.gemocc").success
    r2 = client.query_points(probes(2)[0])
    np.testing.assert_array_equal(np.asarray(r2.state), state)
    np.testing.assert_allclose(np.asarray(r2.p_occ), p_occ_pts, rtol=1e-6)
    assert node2.stop(signal.SIGTERM) == 0  # SIGTERM is handled like SIGINT


def test_boxes_too_large_to_evaluate_are_refused_and_the_map_is_kept(start_node, client, write_params, tmp_path):
    params = write_params(
        tmp_path / "p.yaml", MapperConfig(), node__queue_size=50, node__input_reliability=RELIABLE, publish_rate=0.0
    )
    node = start_node(params)
    client.wait_for_node()
    publish_sequence(client)
    wait_integrated(client)
    surf = probes(2)[0]
    before = client.query_points(surf)
    assert before.success and (np.asarray(before.state) == STATE_OCCUPIED).mean() > 0.9

    # A box whose cell count overflows a float is refused as too large, like any other.
    huge = client.query_box([0.0, 0.0, 0.0], [1e300, 1.0, 1.0], 1e-3)
    assert not huge.success and "cells" in huge.message and "internal error" not in huge.message, huge.message

    # A box of one cell of 1000 km: one cell for the service's checks, but sampled at box_sample_resolution
    # it is 2e7^3 sub-cells; refused with that named, not attempted (it used to fail inside numpy).
    bad = client.query_box([0.0, 0.0, 0.0], [1.0, 1.0, 1.0], 1e6)
    assert not bad.success and "sub-cells" in bad.message and "internal error" not in bad.message, bad.message
    assert len(bad.state) == 0

    # The node is still there, answers as before, and its map is intact.
    assert node.proc.poll() is None, node.output()[-3000:]
    seen = client.diag_count
    client.wait_for(lambda: client.diag_count > seen, 10, what="/diagnostics after the failed query")
    after = client.query_points(surf)
    assert after.success, after.message
    np.testing.assert_array_equal(np.asarray(after.state), np.asarray(before.state))
    np.testing.assert_array_equal(np.asarray(after.p_occ), np.asarray(before.p_occ))
    assert client.query_box([0.0, 0.0, 0.0], [5.0, 4.0, 2.6], 0.2).success
    assert client.save("after.gemocc").success and (tmp_path / "maps" / "after.gemocc").is_file()
    assert node.stop() == 0, node.output()[-3000:]


def test_tf_mode_and_queries_in_another_frame(start_node, client, write_params, tmp_path):
    params = write_params(
        tmp_path / "p.yaml", MapperConfig(), pose_source="tf", node__queue_size=50, node__input_reliability=RELIABLE
    )
    node = start_node(params)
    client.wait_for_node()
    publish_sequence(client, tf=True)
    wait_integrated(client)
    check_map(client)
    # Points given in the camera frame of the last TF stamp are transformed through the TF buffer.
    last = ROOM.observation(N - 1, N)
    surf_map = probes(N - 1)[0]
    T = last.T_world_cam
    surf_cam = (surf_map - T[:3, 3]) @ T[:3, :3]
    r_cam = client.query_points(surf_cam, frame_id="camera_optical", stamp=last.stamp)
    assert r_cam.success, r_cam.message
    r_map = client.query_points(surf_map)
    np.testing.assert_array_equal(np.asarray(r_cam.state), np.asarray(r_map.state))
    unknown = client.query_points(OUTSIDE, frame_id="nowhere")
    assert not unknown.success and "nowhere" in unknown.message
    assert node.stop() == 0


def test_overload_drops_per_policy_and_keeps_answering(start_node, client, write_params, tmp_path):
    params = write_params(
        tmp_path / "p.yaml",
        MapperConfig(),
        node__queue_size=2,
        node__input_reliability=RELIABLE,
        node__diagnostics_period=0.5,
        publish_rate=0.0,
    )
    node = start_node(params)
    client.wait_for_node()
    room = BoxRoom()  # 320x240
    frames = [room.observation(i, 30, stamp=i / 30.0) for i in range(30)]
    latencies = []
    deadline = time.monotonic() + 60.0
    i = 0
    # Frames back to back until the node reports a full queue: faster than any worker integrates, however fast
    # this machine is, and no fixed rate to outrun.
    while client.diag("dropped.queue_full") == 0:
        assert time.monotonic() < deadline, f"no queue_full drop after {i} frames: {client.diagnostics}"
        obs = frames[i % len(frames)]
        obs.stamp = i / 30.0
        client.publish_frame(obs, semantic=False)
        if i % 10 == 5:
            t0 = time.perf_counter()
            r = client.query_points(OUTSIDE)
            latencies.append(time.perf_counter() - t0)
            assert r.success
        i += 1
        time.sleep(0.005)
    client.wait_for(lambda: client.diag("queue_length") == 0, 60, what="the queue to drain")

    def accounted() -> bool:  # every synchronized frame is integrated or counted as dropped
        return client.diag("integrated") + client.diag("dropped") >= client.diag("frames_synced")

    client.wait_for(accounted, 30, what="every synced frame integrated or dropped")
    integrated, dropped = client.diag("integrated"), client.diag("dropped")
    assert integrated > 0 and dropped > 0
    assert client.diag("frames_synced") <= client.diag("received.camera/image") <= i
    assert client.diagnostics["_message"].startswith(("dropping", "integrating"))
    assert latencies and max(latencies) < 5.0, latencies  # queries are answered while frames integrate
    assert node.stop() == 0
