"""MappingPipeline: messages in (rclpy and rosbags flavours), synchronized observations to the mapper, drops counted."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from gem_occ_ros.config import MapperConfig
from gem_occ_ros.data.box_room import BoxRoom
from gem_occ_ros.errors import InputError
from gem_occ_ros.mapper import Mapper
from gem_occ_ros.pipeline import MappingPipeline, RateLimitedLog
from gem_occ_ros.predictor.oracle import OraclePredictor
from gem_occ_ros.ros.feed import frame_messages
from gem_occ_ros.sync import PUBLISH_ORDER
from gem_occ_ros.types import LocalEvidence, Observation

ROOM = BoxRoom(width=64, height=48)


class RecordingPredictor(OraclePredictor):
    """The oracle predictor, recording every observation the mapper hands it; optionally slow or failing."""

    def __init__(self, *, delay: float = 0.0, fail: bool = False) -> None:
        super().__init__()
        self.seen: list[Observation] = []
        self.started = threading.Event()
        self.delay, self.fail = delay, fail

    def predict(self, obs: Observation) -> LocalEvidence:
        self.started.set()
        if self.fail:
            raise RuntimeError("this predictor always fails")
        time.sleep(self.delay)
        self.seen.append(obs)
        return super().predict(obs)


def config(**node) -> MapperConfig:
    cfg = MapperConfig()
    for k, v in node.items():
        setattr(cfg.node, k, v)
    return cfg


def flat_mapper(predictor: RecordingPredictor | None = None) -> Mapper:
    """A real Mapper over the flat memory (small and fast), with ``predictor`` (default: a recording one)."""
    cfg = MapperConfig()
    cfg.hierarchy.enabled = False
    return Mapper(cfg, predictor=predictor or RecordingPredictor())


def seen(m: Mapper) -> list[Observation]:
    """The observations the mapper integrated, in order (its predictor saw each once)."""
    predictor = m.predictor
    assert isinstance(predictor, RecordingPredictor)
    return predictor.seen


def feed(p: MappingPipeline, obs, *, camera: str = "camera", skip=(), **kw) -> None:
    msgs = frame_messages(obs, **kw)
    for stream in PUBLISH_ORDER:
        if stream in msgs and stream not in skip:
            p.on_stream(camera, stream, msgs[stream])


def frames(n: int):
    return [ROOM.observation(i, n) for i in range(n)]


def test_topic_mode_frames_reach_the_mapper_with_their_data():
    m = flat_mapper()
    p = MappingPipeline(config(), mapper=m, realtime=False)
    seq = frames(3)
    for o in seq:
        feed(p, o)
    assert p.drain() >= 0
    assert [o.stamp for o in seen(m)] == pytest.approx([o.stamp for o in seq], abs=1e-9)
    got, want = seen(m)[1], seq[1]
    np.testing.assert_array_equal(got.rgb, want.rgb)
    np.testing.assert_allclose(got.depth, want.depth)
    np.testing.assert_array_equal(got.semantic, want.semantic)
    np.testing.assert_allclose(got.K, want.K)
    np.testing.assert_allclose(got.T_world_cam, want.T_world_cam, atol=1e-9)
    st = p.stats()
    assert st.integrated == 3 and st.dropped == 0 and st.received["camera/image"] == 3
    assert st.num_gaussians == m.num_gaussians > 0 and st.memory_mb == pytest.approx(m.memory_bytes() / 1e6)
    assert st.map_version == 3 and m.frames == 3


def test_depth_16uc1_and_missing_semantic():
    m = flat_mapper()
    p = MappingPipeline(config(stream_idle_timeout=0.0), mapper=m, realtime=False)
    o = ROOM.observation(0, 4)
    feed(p, o, depth_encoding="16UC1", semantic=False)
    p.drain()
    (got,) = seen(m)
    assert got.semantic is None
    np.testing.assert_allclose(got.depth, np.round(o.depth * 1000) / 1000, atol=1e-6)


def test_rosbags_messages_work_like_rclpy_ones():
    from rosbags.typesys import Stores, get_typestore

    typestore = get_typestore(Stores.ROS2_JAZZY)
    m = flat_mapper()
    p = MappingPipeline(config(), mapper=m, realtime=False)
    seq = frames(2)
    for o in seq:
        feed(p, o, msg_type=typestore)
    p.drain()
    assert len(seen(m)) == 2
    np.testing.assert_array_equal(seen(m)[0].rgb, seq[0].rgb)


def test_pose_in_another_frame_is_dropped_and_counted():
    warnings: list[str] = []
    p = MappingPipeline(config(), mapper=flat_mapper(), realtime=False, on_warning=warnings.append)
    feed(p, ROOM.observation(0, 2), map_frame="odom")
    p.drain()
    assert p.stats().drops == {"bad_message": 1}
    assert "expected the map frame 'map'" in warnings[0]


def tf_chain(p: MappingPipeline, seq, *, static: bool = True):
    """map -> odom static (identity), odom -> camera_optical at each frame's stamp."""
    from gem_occ_ros.ros.feed import tf_message

    if static:
        p.on_tf(tf_message([("map", "odom", 0.0, np.eye(4))]), static=True)
    for o in seq:
        p.on_tf(tf_message([("odom", "camera_optical", o.stamp, o.T_world_cam)]))


def test_tf_mode_poses_from_a_chain_interpolated():
    cfg = config()
    cfg.pose_source = "tf"
    m = flat_mapper()
    p = MappingPipeline(cfg, mapper=m, realtime=False)
    seq = frames(4)
    # TF only at frames 0 and 2 (and 3): frame 1's pose is interpolated between them.
    tf_chain(p, [seq[0], seq[2], seq[3]])
    for o in seq:
        feed(p, o, skip=("pose",))
    p.drain()
    assert len(seen(m)) == 4
    np.testing.assert_allclose(seen(m)[2].T_world_cam, seq[2].T_world_cam, atol=1e-9)
    T1 = seen(m)[1].T_world_cam
    mid = 0.5 * (seq[0].T_world_cam[:3, 3] + seq[2].T_world_cam[:3, 3])
    np.testing.assert_allclose(T1[:3, 3], mid, atol=1e-9)


def test_tf_arriving_after_the_image_is_waited_for():
    cfg = config()
    cfg.pose_source = "tf"
    m = flat_mapper()
    p = MappingPipeline(cfg, mapper=m, realtime=False)
    seq = frames(2)
    for o in seq:
        feed(p, o, skip=("pose",))
    assert seen(m) == []  # late TF: the frames wait, nothing is dropped
    tf_chain(p, seq)
    p.drain()
    assert len(seen(m)) == 2 and p.stats().dropped == 0


def test_missing_tf_is_dropped_with_one_rate_limited_warning():
    cfg = config(sync_timeout=0.1)
    cfg.pose_source = "tf"
    warnings: list[str] = []
    p = MappingPipeline(cfg, mapper=flat_mapper(), realtime=False, on_warning=warnings.append)
    for o in frames(6):
        feed(p, o, skip=("pose",))
    p.drain()
    st = p.stats()
    assert st.drops == {"no_tf": 6} and st.integrated == 0
    assert len(warnings) == 1 and "'camera_optical' is unknown" in warnings[0]


def test_realtime_drop_oldest_and_keep_latest():
    seq = frames(5)
    m = flat_mapper()
    p = MappingPipeline(config(queue_size=2), mapper=m)
    for o in seq:
        feed(p, o)
    st = p.stats()
    assert st.drops == {"queue_full": 3} and st.queue_length == 2
    p.drain()
    assert [o.stamp for o in seen(m)] == pytest.approx([seq[3].stamp, seq[4].stamp], abs=1e-9)

    m = flat_mapper()
    p = MappingPipeline(config(queue_policy="keep_latest"), mapper=m)
    for o in seq:
        feed(p, o)
    assert p.stats().drops == {"superseded": 4}
    p.drain()
    assert [o.stamp for o in seen(m)] == pytest.approx([seq[4].stamp], abs=1e-9)


def test_offline_back_pressure_never_drops():
    m = flat_mapper()
    p = MappingPipeline(config(queue_size=1), mapper=m, realtime=False)
    for o in frames(5):
        feed(p, o)
    p.drain()
    assert len(seen(m)) == 5 and p.stats().dropped == 0


def test_multi_camera_group():
    cfg = config()
    cfg.cameras = ["front", "back"]
    m = flat_mapper()
    p = MappingPipeline(cfg, mapper=m, realtime=False)
    seq = frames(2)
    for o in seq:
        feed(p, o, camera="front")
        feed(p, o, camera="back")
    p.drain()
    # Two integrations (one group per stamp), each of both cameras in the order of ``cameras``.
    assert m.frames == 2 and p.stats().integrated == 2
    assert [o.camera for o in seen(m)] == ["front", "back", "front", "back"]
    assert seen(m)[0].stamp == seen(m)[1].stamp != seen(m)[2].stamp


def test_queries_answer_during_the_prediction_and_wait_for_the_fusion():
    """A frame takes the map only to fuse: a query during its prediction answers at once from the map as it was;
    one during its fusion waits for the whole frame, never seeing it half-integrated."""
    slow = RecordingPredictor(delay=1.0)
    m = flat_mapper(slow)
    p = MappingPipeline(config(), mapper=m)
    feed(p, ROOM.observation(0, 1))
    fusing, release = threading.Event(), threading.Event()
    fuse = m.integrate_evidence

    def held_fuse(evidences):  # the fusion step, held open until the test lets it finish
        fusing.set()
        release.wait(10)
        return fuse(evidences)

    m.integrate_evidence = held_fuse
    worker = threading.Thread(target=p.process_next)
    worker.start()
    assert slow.started.wait(10)  # the worker is predicting now
    p.query(np.zeros((3, 3)))
    assert m.frames == 0 and not slow.seen  # answered while the predictor was still at work
    assert fusing.wait(10)
    answered = threading.Event()
    frames_seen: list[int] = []
    q = threading.Thread(target=lambda: (p.query(np.zeros((3, 3))), frames_seen.append(m.frames), answered.set()))
    q.start()
    assert not answered.wait(0.3)  # waits for the frame in flight
    release.set()
    worker.join()
    q.join()
    assert frames_seen == [1] and len(seen(m)) == 1


def test_rate_limited_log():
    out: list[str] = []
    t = [0.0]
    log = RateLimitedLog(out.append, period=5.0, clock=lambda: t[0])
    for _ in range(3):
        log("k", "msg")
    t[0] = 6.0
    log("k", "msg")
    log("other", "x")
    assert out == ["msg", "msg (2 more like this in the last 6 s)", "x"]


def test_reset_discards_queued_frames():
    m = flat_mapper()
    p = MappingPipeline(config(), mapper=m)
    feed(p, ROOM.observation(0, 1))
    p.reset()
    assert p.stats().drops == {"reset": 1} and p.stats().queue_length == 0


def test_real_mapper_replay_is_deterministic_and_matches_ground_truth():
    room = BoxRoom(width=160, height=120)
    seq = [room.observation(i, 8) for i in range(8)]

    def run():
        p = MappingPipeline(MapperConfig(), realtime=False)
        for o in seq:
            feed(p, o)
        p.drain()
        return p

    a, b = run(), run()
    assert a.stats().integrated == 8
    assert a.stats().num_gaussians == b.stats().num_gaussians > 0
    # Surface points seen by frame 2 are occupied with the right label; points half-way there are free.
    T, depth, labels = seq[2].T_world_cam, seq[2].depth, seq[2].semantic
    v, u = np.mgrid[4:120:12, 4:160:12]
    z = depth[v, u]
    K = room.K
    pc = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], -1).reshape(-1, 3)
    surf = pc @ T[:3, :3].T + T[:3, 3]
    r = a.query(surf)
    assert (r.state == 2).mean() > 0.9
    assert (r.label[r.state == 2] == labels[v, u].ravel()[r.state == 2]).mean() > 0.9
    free = a.query(T[:3, 3] + 0.5 * (surf - T[:3, 3]))
    assert (free.state == 1).mean() > 0.9
    rb = b.query(surf)
    np.testing.assert_array_equal(r.state, rb.state)
    np.testing.assert_array_equal(r.p_occ, rb.p_occ)


def test_submap_graph_single_submap_then_the_hierarchy_graph():
    p = MappingPipeline(config(), mapper=flat_mapper(), realtime=False)
    submaps, edges, active = p.submap_graph()  # the flat memory has no graph: one submap spanning the map
    assert [s.id for s in submaps] == [0] and edges == [] and active == 0
    assert submaps[0].active and submaps[0].num_gaussians == 0

    # The two-room warm-up scene maps into two room submaps joined at the door.
    from gem_occ_ros.pipeline.warm_up import warm_up_config, warm_up_steps

    m = Mapper(warm_up_config(MapperConfig()))
    for step in warm_up_steps():
        if not isinstance(step, str):
            m.integrate(step)
    graph = m.submap_graph()
    assert graph is not None and len(graph.nodes) == 2 and len(graph.edges) == 1
    p = MappingPipeline(config(), mapper=m, realtime=False)
    submaps, edges, active = p.submap_graph()
    assert [s.to_dict() for s in submaps] == [s.to_dict() for s in graph.nodes]
    assert edges == graph.edges and active == graph.active_submap
    assert [s.id for s in p.submaps()] == [s.id for s in graph.nodes]
    p.config.node.publish_scope = "submap"
    lo, hi = p.publish_box()
    res = p.config.node.publish_resolution
    node = graph.node(active)
    np.testing.assert_allclose(lo, np.asarray(node.bounds_min) - res)
    np.testing.assert_allclose(hi, np.asarray(node.bounds_max) + res)


_KERNELS_AFTER_WARM_UP = r"""
import json, sys
import numpy as np
from numba.core.dispatcher import Dispatcher
from gem_occ_ros.config import MapperConfig
from gem_occ_ros.errors import InputError
from gem_occ_ros.data.sim import PANO_FACES, iter_frames, make_scene
from gem_occ_ros.pipeline import MappingPipeline


def signatures():
    out = {}
    for name, mod in list(sys.modules.items()):
        if name.startswith("gem_occ_ros") and mod is not None:
            for v in vars(mod).values():
                if isinstance(v, Dispatcher):
                    out[f"{v.py_func.__module__}.{v.py_func.__name__}"] = len(v.signatures)
    return out


scene = make_scene("building", 0, floors=1)
groups = [f.observation for f in iter_frames(scene, 0, frames=int(sys.argv[1]), pano=True, pano_size=24)]
p = MappingPipeline(MapperConfig(cameras=[f"cam_{f}" for f in PANO_FACES]))  # the default config otherwise
p.warm_up()
before = signatures()
for g in groups:
    with p.locked_mapper() as m:
        m.integrate(g)
with p.locked_mapper() as m:
    events = [e[0] for e in m.memory.events]
lo, hi = scene.bounds()
p.query(np.random.default_rng(0).uniform(lo, hi, (2000, 3)))
p.query_box(lo, hi, 0.1)
p.occupied_voxels()
p.save(sys.argv[2])
p.load(sys.argv[2])
p.query_box(lo, hi, 0.05)
after = signatures()
print(json.dumps({
    "new": {k: [before.get(k, 0), n] for k, n in after.items() if n > before.get(k, 0)},
    "deactivated": events.count("deactivate"),
}))
"""


def test_warm_up_compiles_every_kernel_a_multi_room_run_uses(tmp_path):
    """After the node's warm-up, mapping a building (rooms leave the local cache as compact submaps) and querying,
    saving and loading it compile nothing more: no first frame or first box query waits for numba.

    Checked in a fresh interpreter, on the kernels' compiled signatures (a kernel loaded from numba's disk cache
    counts as compiled too), so the other tests of this session do not hide a kernel the warm-up misses.
    """
    import json
    import subprocess
    import sys

    run = subprocess.run(
        [sys.executable, "-c", _KERNELS_AFTER_WARM_UP, "20", str(tmp_path / "m.gemocc")],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr[-3000:]
    out = json.loads(run.stdout.strip().splitlines()[-1])
    assert out["deactivated"] >= 1, out  # the run did take rooms out of the cache (else the check is vacuous)
    assert out["new"] == {}, f"kernels first compiled after the warm-up (name: [before, after]): {out['new']}"


def test_warm_up_of_a_mapper_that_cannot_is_a_warning_not_an_error():
    warnings: list[str] = []
    p = MappingPipeline(config(), mapper=flat_mapper(RecordingPredictor(fail=True)), on_warning=warnings.append)
    assert p.warm_up() >= 0.0
    assert len(warnings) == 1 and "warm-up failed" in warnings[0]
    assert p.stats().integrated == 0 and p.map_version == 0  # the real map is untouched


def test_box_cells_of_huge_boxes_is_counted_or_refused():
    p = MappingPipeline(config(), mapper=flat_mapper())
    assert p.box_cells(np.zeros(3), np.array([6.0, 4.0, 2.5]), 0.05) == 120 * 80 * 50
    # 1e306 x 1e6 x 1e6 cells: more than a float holds, still counted exactly (and refused by any limit).
    assert p.box_cells(np.zeros(3), np.array([1e300, 1.0, 1.0]), 1e-6) > 10**317
    with pytest.raises(InputError, match="more cells than can be counted"):
        p.box_cells(np.zeros(3), np.array([1e300, 1.0, 1.0]), 1e-45)


def test_stats_break_the_integrate_time_down_by_stage():
    p = MappingPipeline(config(), mapper=flat_mapper(RecordingPredictor(delay=0.05)))
    for i in range(2):
        feed(p, ROOM.observation(i, 2))
        p.drain()
    ms = p.stats().stage_ms
    assert {"predictor", "wait_map", "evidence", "free_space", "match_fuse", "total"} <= set(ms), ms
    assert ms["predictor"] >= 50.0  # the predictor's own sleep is in its stage
    assert ms["total"] >= ms["predictor"] + ms["evidence"]
