"""``gem-occ demo`` end to end (reduced: a few small frames): real node and player processes over localhost DDS."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_demo_end_to_end(tmp_path, ros_env):
    out = tmp_path / "demo"
    cmd = [sys.executable, "-m", "gem_occ_ros.cli", "demo", "--scene", "room", "--frames", "12",
           "--width", "160", "--height", "120", "--out", str(out)]  # fmt: skip
    proc = subprocess.run(cmd, env=ros_env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    for row in ("frames", "input Hz", "integrate Hz", "dropped", "Gaussians", "MB", "query latency", "IoU", "mIoU"):
        assert f"| {row}" in proc.stdout
    assert proc.stdout.rstrip().splitlines()[-1].endswith("node.log")  # ends with where the files are
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 12 and summary["integrated"] >= 1
    assert summary["integrated"] + summary["dropped"] <= 12
    assert summary["gaussians"] > 0 and summary["query_box_cells"] > 0
    assert summary["iou"] is not None and 0 < summary["iou"] <= 1
    assert summary["node_exit"] == 0
    assert (out / "map.png").stat().st_size > 10_000
    assert (out / "maps" / "demo.gemocc").is_file()
