"""The quick subset of ``gem-occ bench suite`` (one noisy-label room, GEM-Occ vs the voxel baselines and OctoMap).

What a user running the suite would notice: the tables and JSON are written with every method's row, and
GEM-Occ's map is better and smaller than the per-frame and pointmap baselines on the same frames.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gem_occ_ros.bench.report import plot_suite
from gem_occ_ros.bench.suite import QUICK, run_suite, suite_markdown


@pytest.fixture(scope="module")
def quick() -> dict:
    # In this process (no dask: `make venv` does not install it).
    return run_suite(QUICK, workers=0)


def test_quick_suite_writes_a_row_per_method(quick: dict, tmp_path: Path) -> None:
    (run,) = quick["runs"]
    assert set(run["methods"]) == {"gem_occ", "per_frame", "pointmap", "octomap"}
    md = suite_markdown(quick)
    for m in run["methods"].values():
        assert f"| {m['name']} |" in md
    (tmp_path / "suite.json").write_text(json.dumps(quick))
    assert json.loads((tmp_path / "suite.json").read_text())["runs"][0]["key"] == run["key"]
    plots = plot_suite(quick["runs"], tmp_path / "plots")
    assert {p.name for p in plots} >= {"progress.png", "per_class.png", "cost_vs_length.png"}
    assert all(p.stat().st_size > 1000 for p in plots)


def test_gem_occ_beats_the_voxel_baselines_on_noisy_labels(quick: dict) -> None:
    m = quick["runs"][0]["methods"]
    gem, per_frame, pointmap = m["gem_occ"], m["per_frame"], m["pointmap"]
    assert gem["iou"] > per_frame["iou"] + 0.03, (gem["iou"], per_frame["iou"])
    assert gem["iou"] > pointmap["iou"] + 0.03, (gem["iou"], pointmap["iou"])
    assert gem["progress_auc"] > per_frame["progress_auc"], (gem["progress_auc"], per_frame["progress_auc"])
    assert gem["memory_mb"] < per_frame["memory_mb"], (gem["memory_mb"], per_frame["memory_mb"])


def test_every_map_is_consistent_when_revisited(quick: dict) -> None:
    for m in quick["runs"][0]["methods"].values():
        assert m["revisit_consistency"] is not None and m["revisit_consistency"] > 0.9, m["name"]
