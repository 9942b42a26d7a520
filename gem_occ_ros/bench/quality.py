"""``gem-occ bench quality``: the three map-quality figures of issue 17 with the peers' in one run.

1. **Free accuracy** on a held-out simulated building (seed 5, 60 frames 320x240, clean depth and labels):
   share of the voxels between a camera and its first hit that the map calls FREE; GEM-Occ and OctoMap.
2. **7-Scenes depth consistency** (``bench.realdata``): share of held-out rays within 5 cm and median
   error; GEM-Occ, Open3D TSDF and OctoMap.
3. **Floor IoU on the demo scene** (the demo's building: seed 0, 150 frames 320x240, clean) against the
   surface ground truth of :mod:`gem_occ_ros.eval`; GEM-Occ and OctoMap (majority labels).

Prints a markdown table and writes JSON.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from gem_occ_ros.bench.realdata import seven_scenes
from gem_occ_ros.bench.report import markdown_table
from gem_occ_ros.bench.sequences import SequenceSpec
from gem_occ_ros.bench.tasks import run_jobs

__all__ = [
    "FLOOR",
    "FREE_SPACE",
    "QUALITY_METHODS",
    "REAL_METHODS",
    "add_arguments",
    "main",
    "quality_markdown",
    "run_quality",
]

FREE_SPACE = SequenceSpec("building", 5, 60, 320, 240, "clean")
FLOOR = SequenceSpec("building", 0, 150, 320, 240, "clean")
QUALITY_METHODS = ["gem_occ", "octomap"]
REAL_METHODS = ["gem_occ", "open3d_tsdf", "octomap"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--realdata", required=True, help="the real-data folder holding tsdf-fusion-python_7scenes (see its README)"
    )
    parser.add_argument("--workers", type=int, default=0, help="dask LocalCluster workers for the two simulations")
    parser.add_argument("--scheduler", default="", help="address of a running dask scheduler")
    parser.add_argument("--json", default="out/bench/quality.json", help="where to write the results")


def run_quality(*, realdata: str, workers: int = 0, scheduler: str = "") -> dict[str, Any]:
    """The three figures (JSON data)."""
    t0 = time.perf_counter()
    free, floor = run_jobs(
        [(FREE_SPACE, QUALITY_METHODS), (FLOOR, QUALITY_METHODS)], workers=workers, scheduler=scheduler
    )
    real = seven_scenes(realdata, REAL_METHODS)
    return {"free_space": free, "floor": floor, "seven_scenes": real, "seconds": time.perf_counter() - t0}


def quality_markdown(res: dict[str, Any]) -> str:
    """The table of the three figures, one row per mapper."""
    names: dict[str, str] = {}
    rows: dict[str, dict[str, Any]] = {}
    for key, m in res["free_space"]["methods"].items():
        names[key] = m["name"]
        rows.setdefault(key, {})["free"] = m["free_accuracy"]
        rows[key]["free_ms"] = m["ms_per_frame"]
    for key, m in res["floor"]["methods"].items():
        names[key] = m["name"]
        rows.setdefault(key, {})["floor"] = m["per_class"].get("floor")
    real = res["seven_scenes"]
    for key, m in real.get("methods", {}).items():
        names[key] = m["name"]
        rows.setdefault(key, {}).update(within=m["share_within"], median=m["median_error"], hz=m["hz"])
    header = [
        "mapper",
        f"free accuracy ({res['free_space']['key']})",
        "ms/frame",
        "7-Scenes within 5 cm",
        "median error (m)",
        "7-Scenes Hz",
        f"floor IoU ({res['floor']['key']})",
    ]
    table = [
        [names[k], r.get("free"), r.get("free_ms"), r.get("within"), r.get("median"), r.get("hz"), r.get("floor")]
        for k, r in rows.items()
    ]
    text = markdown_table(header, table)
    if "skipped" in real:
        text += f"\n\n7-Scenes skipped: {real['skipped']}"
    for part in (res["free_space"], res["floor"]):
        for k, why in part["skipped"].items():
            text += f"\n- skipped {k}: {why}"
    for k, why in real.get("skipped_methods", {}).items():
        text += f"\n- skipped {k}: {why}"
    return text + "\n"


def main(args: argparse.Namespace) -> int:
    res = run_quality(realdata=args.realdata, workers=args.workers, scheduler=args.scheduler)
    print(quality_markdown(res))
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1))
    print(f"[quality] {res['seconds']:.0f} s; wrote {out}")
    return 0
