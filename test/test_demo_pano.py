"""``gem-occ demo --pano`` (reduced): a 6-camera pano-group building sequence mapped by the real node over DDS."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest
from demo_support import classes_drawn, reliable_config

from gem_occ_ros.data import sim

pytestmark = [pytest.mark.ros, pytest.mark.slow]

FRAMES = 16  # viewpoints 1.2 m apart: enough tour to leave the first room (the hierarchy segments every 10)
# One group per second: the node's queue absorbs the normal integrate spikes, and at least 11 groups reach
# the map, so it is segmented into rooms.
RATE = 1.0
# Bounds below the figures of this reduced run (16 of 16 groups integrated, 49 ms mean / 143 ms max; IoU 0.86 and
# mIoU 0.86 on the voxels the map knows, 0.33 / 0.30 on all the depth saw; 97 % of the probe points answered
# right; 7 submaps, 4 edges), with room for a group dropped by a busy machine.
MIN_INTEGRATED = math.ceil(0.9 * FRAMES)
MIN_IOU, MIN_MIOU, MIN_IOU_OBSERVED, MIN_POINT_ACCURACY = 0.75, 0.7, 0.25, 0.9


def test_demo_pano_building_end_to_end(tmp_path, ros_env):
    out = tmp_path / "demo_pano"
    config = reliable_config(tmp_path / "gem_occ.yaml")  # every image of every camera arrives
    cmd = [sys.executable, "-m", "gem_occ_ros.cli", "demo", "--pano", "--scene", "building", "--floors", "1",
           "--frames", str(FRAMES), "--rate", str(RATE), "--pano-size", "48", "--config", str(config),
           "--out", str(out)]  # fmt: skip
    proc = subprocess.run(cmd, env=ros_env, capture_output=True, text=True, timeout=400)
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
    assert summary["integrated"] >= MIN_INTEGRATED, summary["drops"]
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

    brief = {k: summary.get(k) for k in ("integrated", "iou", "miou", "iou_observed", "query_point_accuracy")}
    assert summary["gaussians"] > 20_000 and summary["query_box_cells"] > 0
    assert summary["iou"] >= MIN_IOU and summary["miou"] >= MIN_MIOU, brief
    assert summary["iou"] <= 1 and summary["miou"] <= 1
    assert summary["iou_observed"] >= MIN_IOU_OBSERVED, brief
    assert summary["query_point_accuracy"] >= MIN_POINT_ACCURACY, brief
    assert summary["node_exit"] == 0
    drawn = classes_drawn(out / "map.png")  # the building: floor, walls and several furnishings
    assert {2, 3} <= drawn and len(drawn) >= 5, drawn
    assert (out / "maps" / "demo.gemocc").is_file()
