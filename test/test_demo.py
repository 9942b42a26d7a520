"""``gem-occ demo`` end to end (reduced: a few small frames): real node and player processes over localhost DDS."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest
from demo_support import classes_drawn, reliable_config

pytestmark = [pytest.mark.ros, pytest.mark.slow]

FRAMES = 12
# Bounds below the figures of this reduced run (12 of 12 integrated; IoU 0.76 and mIoU 0.78 on the voxels the
# map knows, 0.54 / 0.51 on all the depth saw; 97 % of the probe points answered right; 70k Gaussians), with
# room for a frame dropped by a busy machine.
MIN_INTEGRATED = math.ceil(0.9 * FRAMES)
MIN_IOU, MIN_MIOU, MIN_IOU_OBSERVED, MIN_POINT_ACCURACY = 0.65, 0.65, 0.4, 0.9


def test_demo_end_to_end(tmp_path, ros_env):
    out = tmp_path / "demo"
    config = reliable_config(tmp_path / "gem_occ.yaml", pose_speed_check=False)
    cmd = [sys.executable, "-m", "gem_occ_ros.cli", "demo", "--scene", "room", "--frames", str(FRAMES),
           "--width", "160", "--height", "120", "--config", str(config), "--out", str(out)]  # fmt: skip
    proc = subprocess.run(cmd, env=ros_env, capture_output=True, text=True, timeout=400)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    for row in ("frames", "input Hz", "integrate Hz", "dropped", "Gaussians", "MB", "query latency", "IoU", "mIoU"):
        assert f"| {row}" in proc.stdout
    assert proc.stdout.rstrip().splitlines()[-1].endswith("node.log")  # ends with where the files are
    summary = json.loads((out / "summary.json").read_text())
    brief = {k: summary.get(k) for k in ("integrated", "dropped", "iou", "miou", "iou_observed", "gaussians")}
    assert summary["frames"] == FRAMES
    assert summary["integrated"] >= MIN_INTEGRATED, brief
    assert summary["integrated"] + summary["dropped"] <= FRAMES
    assert summary["gaussians"] > 20_000 and summary["query_box_cells"] > 0, brief
    assert summary["iou"] >= MIN_IOU and summary["miou"] >= MIN_MIOU, brief
    assert summary["iou"] <= 1 and summary["miou"] <= 1
    assert summary["iou_observed"] >= MIN_IOU_OBSERVED, brief
    assert summary["query_point_accuracy"] >= MIN_POINT_ACCURACY, summary["query_point_accuracy"]
    assert summary["node_exit"] == 0
    # The picture shows the room: floor, walls and several furnishings in their class colours.
    drawn = classes_drawn(out / "map.png")
    assert {2, 3} <= drawn and len(drawn) >= 5, drawn
    assert (out / "maps" / "demo.gemocc").is_file()
