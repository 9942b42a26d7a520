"""``gem-occ bench building`` on a small building: it runs end to end and its table means what it says."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow


def test_bench_building_reports_both_memories_on_the_same_evidence(tmp_path):
    out = tmp_path / "building.json"
    cmd = [sys.executable, "-m", "gem_occ_ros.cli", "bench", "building", "--seeds", "0", "--floors", "1",
           "--frames", "120", "--size", "96x72", "--local-queries", "2", "--json", str(out)]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "purity" in proc.stdout and "MB/m2 hier" in proc.stdout
    (row,) = json.loads(out.read_text())["rows"]
    assert row["frames"] == 120 and row["cameras"] == 1 and row["rooms"] == 6
    # Rooms become submaps that agree with the simulator's room ids; doorways seen become edges.
    assert row["submaps"] >= 2 and row["purity"] >= 0.9 and row["coverage"] >= 0.9
    assert row["edges_through_wall"] == 0 and row["doorway_recall"] >= 0.5
    # The hierarchy holds the same map in less memory, with (almost) the same accuracy.
    assert row["mb_hier"] < row["mb_flat"] and row["mb_per_m2_hier"] < row["mb_per_m2_flat"]
    assert abs(row["iou_hier"] - row["iou_flat"]) < 2.0 and row["iou_flat"] > 50
    assert abs(row["iou_seen_hier"] - row["iou_seen_flat"]) < 2.0 and row["iou_seen_flat"] > 20
    for key in ("local_query_ms_flat", "local_query_ms_hier", "building_query_ms_flat", "building_query_ms_hier",
                "integrate_p95_ms_flat", "integrate_p95_ms_hier"):  # fmt: skip
        assert row[key] > 0
    # Level of detail: the summaries' answer of the whole building against the exact fine one, pooled.
    assert "IoU vs pooled" in proc.stdout
    assert row["lod_exact_iou_pooled"] == 1.0  # the exact coarse answer is the fine one max-pooled
    assert row["lod_iou_pooled"] >= 0.9 and row["lod_mb"] > 0
    assert row["lod_query_ms"] > 0 and row["lod_fine_query_ms"] > 0
