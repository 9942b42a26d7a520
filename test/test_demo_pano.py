"""``gem-occ demo --pano`` (reduced): a 6-camera pano-group building sequence mapped by the real node over DDS."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from gem_occ_ros.data import sim

pytestmark = [pytest.mark.ros, pytest.mark.slow]

FRAMES = 16  # viewpoints 1.2 m apart: enough tour to leave the first room (the hierarchy segments every 10)
# One group per second: the node's queue absorbs the normal integrate spikes, and at least 11 groups reach
# the map, so it is segmented into rooms.
RATE = 1.0


def test_demo_pano_building_end_to_end(tmp_path, ros_env):
    out = tmp_path / "demo_pano"
    cmd = [sys.executable, "-m", "gem_occ_ros.cli", "demo", "--pano", "--scene", "building", "--floors", "1",
           "--frames", str(FRAMES), "--rate", str(RATE), "--pano-size", "48", "--out", str(out)]  # fmt: skip
    proc = subprocess.run(cmd, env=ros_env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    for row in ("frames", "integrate Hz", "dropped", "Gaussians", "MB", "query latency", "IoU", "mIoU", "submap graph"):
        assert f"| {row}" in proc.stdout
    assert "pano groups of 6 cameras" in proc.stdout
    summary = json.loads((out / "summary.json").read_text())
    cameras = [f"cam_{face}" for face in sim.PANO_FACES]
    assert summary["pano"] is True and summary["cameras"] == cameras
    assert summary["frames"] == FRAMES

    # The node (its own /diagnostics) integrated whole groups of 6 cameras, not single images.
    assert summary["images_received"] == {c: FRAMES for c in cameras}, summary["images_received"]
    assert summary["frames_synced"] == FRAMES  # one synced frame per stamp, each holding six images
    assert summary["partial_groups"] == 0
    assert summary["integrated"] >= FRAMES // 2, summary["drops"]
    assert summary["integrated"] + summary["dropped"] <= FRAMES
    assert summary["drops"].get("integrate_error", 0) == 0

    # The building graph the node published on gem_occ/submap_graph, and its markers.
    g = summary["submap_graph"]
    assert g is not None, "nothing received on gem_occ/submap_graph"
    assert g["frame_id"] == "map" and g["submaps"] >= 2 and g["edges"] >= 1, g
    assert g["active_is_a_submap"] and g["edges_between_submaps"]
    mk = g["markers"]
    assert mk is not None, "nothing received on gem_occ/submap_graph_markers"
    assert mk["delete_all_first"] and mk["frame_ids"] == ["map"]
    assert mk["cubes"] == g["submaps"] == mk["texts"] and mk["cubes_positive_size"]
    assert mk["line_points"] == 4 * g["edges"]  # submap centre -> doorway -> other submap, per edge
    # The saved map holds the same graph as the last one published.
    saved = summary["map_submap_graph"]
    assert saved is not None and (saved["submaps"], saved["edges"]) == (g["submaps"], g["edges"])

    assert summary["gaussians"] > 0 and summary["query_box_cells"] > 0
    assert summary["iou"] is not None and 0 < summary["iou"] <= 1
    assert summary["miou"] is not None and summary["miou"] > 0
    assert summary["node_exit"] == 0
    assert (out / "map.png").stat().st_size > 10_000
    assert (out / "maps" / "demo.gemocc").is_file()
