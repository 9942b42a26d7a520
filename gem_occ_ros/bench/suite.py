"""``gem-occ bench suite``: GEM-Occ, its baselines and ablations, OctoMap and Open3D on fixed simulator seeds.

Sequences (fixed seeds): rooms and buildings, clean and noisy (``bench.sequences.NOISE``: Kinect-like depth
noise, 15 % wrongly labelled image area, 1 cm / 0.3 deg pose noise; ``labels20``: 20 % label flips alone),
rooms of growing length and buildings of growing size for the cost curves. Every sequence is one task for
``dask.distributed`` (a LocalCluster by default, ``--scheduler ADDRESS`` for a running one; ``--workers 0``
runs in this process, without dask). Writes ``suite.json``, ``suite.md`` and plots into ``--out``, and
with ``--realdata`` the 7-Scenes depth-consistency table. ``--quick`` is the subset ``make test`` runs.

Time: the full suite with ``--quality --realdata`` took 14 minutes with 2 workers on a shared 2-core machine
(8 sequences, 13.9 minutes; BENCHMARKS.md), the quick subset about a minute.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path
from typing import Any

from gem_occ_ros.bench.quality import FLOOR, FREE_SPACE, QUALITY_METHODS, REAL_METHODS, quality_markdown
from gem_occ_ros.bench.report import markdown_table, plot_suite
from gem_occ_ros.bench.sequences import SequenceSpec
from gem_occ_ros.bench.tasks import run_jobs
from gem_occ_ros.eval.baselines import ABLATIONS, BASELINES
from gem_occ_ros.eval.peers import peer_status

__all__ = [
    "FULL",
    "QUICK",
    "add_arguments",
    "benchmarks_markdown",
    "main",
    "quality_part",
    "real_markdown",
    "run_suite",
    "suite_markdown",
]

PEERS = ["octomap", "open3d_tsdf"]
MAIN_METHODS = ["gem_occ", *BASELINES, *PEERS]
ALL_METHODS = [*MAIN_METHODS, *(f"ablation:{k}" for k in ABLATIONS)]

QUICK: list[tuple[SequenceSpec, list[str]]] = [
    (SequenceSpec("room", 0, 20, noise="labels20"), ["gem_occ", "per_frame", "pointmap", "octomap"]),
]
"""The quick subset: one room with 20 % label flips, GEM-Occ against the voxel baselines and OctoMap."""

COST = ["gem_occ", "flat", "pointmap", "octomap", "open3d_tsdf"]
FULL: list[tuple[SequenceSpec, list[str]]] = [
    (SequenceSpec("room", 0, 40, 320, 240, "noisy"), ALL_METHODS),
    (SequenceSpec("room", 0, 40, 320, 240, "clean"), MAIN_METHODS),
    (SequenceSpec("room", 1, 40, 160, 120, "labels20"), MAIN_METHODS),
    (FREE_SPACE, MAIN_METHODS),
    (SequenceSpec("room", 3, 120, 160, 120, "noisy"), COST),
    (SequenceSpec("building", 1, 40, 160, 120, "noisy", rooms_per_side=2), COST),
    (SequenceSpec("building", 1, 40, 160, 120, "noisy", rooms_per_side=4), COST),
]
"""The full suite: the first sequence carries the ablations; the 150-frame room the cost-vs-length curve, the
last two buildings (2 and 4 rooms per corridor side) the cost-vs-size curve."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--quick", action="store_true", help="the small subset (about a minute; the full suite about 15 minutes)"
    )
    parser.add_argument("--out", default="out/bench/suite", help="folder of suite.json, suite.md and the plots")
    parser.add_argument("--workers", type=int, default=2, help="dask LocalCluster workers; 0 = no dask")
    parser.add_argument("--scheduler", default="", help="address of a running dask scheduler (tcp://host:port)")
    parser.add_argument(
        "--realdata",
        default="",
        help="real-data folder (tsdf-fusion-python_7scenes, nvblox_testdata) for the 7-Scenes table",
    )
    parser.add_argument("--no-plots", action="store_true", help="tables and JSON only")
    parser.add_argument(
        "--quality", action="store_true", help="add the three figures of `bench quality` (one more sequence)"
    )
    parser.add_argument("--benchmarks", default="", help="also write this markdown document (BENCHMARKS.md)")


def run_suite(
    jobs: list[tuple[SequenceSpec, list[str]]], *, workers: int = 0, scheduler: str = "", realdata: str = ""
) -> dict[str, Any]:
    """Run every job; returns the suite's JSON data (machine, seconds, runs, peers' status, real data)."""
    t0 = time.perf_counter()
    runs = run_jobs(jobs, workers=workers, scheduler=scheduler)
    out: dict[str, Any] = {
        "machine": _machine(),
        "runs": runs,
        "peers": {p: peer_status(p) or "available" for p in PEERS},
    }
    if realdata:
        from gem_occ_ros.bench.realdata import few_frame_sets, seven_scenes

        out["seven_scenes"] = seven_scenes(realdata, REAL_METHODS)
        out["few_frames"] = few_frame_sets(realdata, REAL_METHODS)
    out["seconds"] = time.perf_counter() - t0
    return out


def _machine() -> dict[str, Any]:
    import os

    return {
        "python": platform.python_version(),
        "cpu": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "system": platform.platform(),
    }


def suite_markdown(res: dict[str, Any]) -> str:
    """The suite's tables."""
    parts = []
    header = ["method", "IoU", "mIoU", "free acc.", "unknown", "progress AUC", "revisit cons.", "ms/frame", "MB"]
    for r in res["runs"]:
        rows = [
            [
                m["name"],
                m["iou"],
                m["miou"],
                m["free_accuracy"],
                m["unknown_rate"],
                m["progress_auc"],
                m["revisit_consistency"],
                m["ms_per_frame"],
                m["memory_mb"],
            ]
            for m in r["methods"].values()
        ]
        parts.append(f"### {r['key']} ({r['seconds']:.0f} s)\n\n" + markdown_table(header, rows))
        for k, why in r["skipped"].items():
            parts.append(f"- skipped {k}: {why}")
        for k, why in r.get("failed", {}).items():
            parts.append(f"- failed {k}: {why}")
    real = [res["seven_scenes"]] if res.get("seven_scenes") else []
    parts += [real_markdown(rs) for rs in real + list(res.get("few_frames", []))]
    return "\n\n".join(parts) + "\n"


def real_markdown(rs: dict[str, Any]) -> str:
    """The depth-consistency table of one real data set (or why it was skipped)."""
    if "skipped" in rs:
        return f"### {rs.get('data', 'real data')}\n\nskipped: {rs['skipped']}"
    hdr = ["method", "share within 5 cm", "median error (m)", "hit share", "ms/frame", "Hz", "MB"]
    rows = [
        [m["name"], m["share_within"], m["median_error"], m["hit_share"], m["ms_per_frame"], m["hz"], m["memory_mb"]]
        for m in rs["methods"].values()
    ]
    title = f"### {rs['data']}: {rs['integrated']} frames {rs['size']} in, {rs['held_out']} held out"
    text = title + "\n\n" + markdown_table(hdr, rows)
    for k, why in rs["skipped_methods"].items():
        text += f"\n- skipped {k}: {why}"
    return text


def quality_part(res: dict[str, Any]) -> dict[str, Any] | None:
    """The three figures of ``bench quality`` from the suite's runs, when the suite ran the two sequences."""
    by_key = {r["key"]: r for r in res["runs"]}
    if FREE_SPACE.key not in by_key or FLOOR.key not in by_key:
        return None
    real = res.get("seven_scenes") or {"skipped": "the suite ran without --realdata"}
    return {"free_space": by_key[FREE_SPACE.key], "floor": by_key[FLOOR.key], "seven_scenes": real}


def benchmarks_markdown(res: dict[str, Any], *, command: str, plots: list[Path], base: Path) -> str:
    """BENCHMARKS.md: the command, machine and time of the run, then its tables and plots."""
    mach = res["machine"]
    lines = [
        "# Benchmarks",
        "",
        f"One run of `{command}` on {mach['cores']} cores ({mach['cpu']}, {mach['system']}, Python {mach['python']}),"
        f" {res['date']}: {res['seconds'] / 60:.0f} minutes ({res['workers']}), on a machine"
        " shared with other jobs (timings are medians of that run: compare rows of one table).",
        "",
        "Every table compares mappers on the same frames (same depth, labels and poses). Scores on simulated"
        " sequences use the surface ground truth of `gem_occ_ros.eval` (docs/evaluation.md): IoU and 11-class mIoU"
        " over the observed voxels (free and unknown answers count as not occupied), free accuracy = share of the"
        " voxels between a camera and its first hit called FREE (the target is built from depth within the"
        " mappers' 5 m max_range), unknown = share of observed voxels called UNKNOWN,"
        " progress AUC over 4 checkpoints, revisit consistency, integrate ms/frame (median after the first fifth) and"
        " MB at the end. Open3D's TSDF carries no labels (mIoU 0) and no free space away from surfaces. Sequence names"
        " read scene-seed-noise-frames-size (`noisy`: Kinect-like depth noise, 15 % of each image in wrongly labelled"
        " blobs, 1 cm / 0.3 deg pose noise; `labels20`: 20 % wrongly labelled, nothing else). REALDATA in the command"
        " is the shared real-data folder the tests read (its README describes each data set).",
        "",
    ]
    lines += [
        "Methods: **GEM-Occ** (default configuration, hierarchical memory, oracle predictor: depth and labels of the"
        " frames); **GEM-Occ flat memory** (one Gaussian store); **per-frame** (5 cm voxels, the last frame that saw a"
        " voxel sets its state and label); **pointmap fusion** (5 cm log-odds voxels with OctoMap's hit/miss and a"
        " label histogram per voxel); **OctoMap** (pyoctomap 1.2.2, 0.05 m, `insertPointCloud` of every valid pixel"
        " from the camera centre, majority label per voxel from the same label images); **Open3D TSDF** (open3d-cpu"
        " 0.20.0 VoxelBlockGrid, 0.05 m, truncation 4 voxels; OCCUPIED where the signed distance is within one voxel"
        " behind to half a voxel in front of the surface). Ablations (first room only) are switches of GEM-Occ's"
        " configuration (`gem_occ_ros/eval/baselines.py`): no free-space evidence (`dl_free` 0 and no FREE answers),"
        " no confidence weighting (every evidence confidence 1: identical to GEM-Occ when the oracle gives every"
        " labelled pixel the same confidence), no merge/prune (`maintenance_period` 0), voxel-like evidence"
        " (isotropic 2.5 cm sigma, one evidence per 5 cm voxel).",
        "",
    ]
    q = quality_part(res)
    if q is not None:
        lines += ["## Map quality: the three figures of `gem-occ bench quality`", "", quality_markdown(q)]
    lines += ["## Simulated sequences (`gem-occ bench suite`)", "", suite_markdown(res)]
    if plots:
        lines += ["## Plots", ""]
        lines += [f"![{p.stem}]({p.relative_to(base).as_posix()})" for p in plots]
    return "\n".join(lines) + "\n"


def main(args: argparse.Namespace) -> int:
    import datetime
    import sys

    jobs = list(QUICK if args.quick else FULL)
    if args.quality:
        jobs.append((FLOOR, QUALITY_METHODS))
    for p in PEERS:
        why = peer_status(p)
        if why:
            print(f"[suite] peer skipped: {why}")
    res = run_suite(jobs, workers=args.workers, scheduler=args.scheduler, realdata=args.realdata)
    res["date"] = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    res["workers"] = (
        f"workers of the scheduler at {args.scheduler}"
        if args.scheduler
        else (f"{args.workers} dask workers" if args.workers > 0 else "in one process, no dask")
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    plots: list[Path] = []
    if args.benchmarks:
        doc = Path(args.benchmarks)
        plot_dir = doc.parent / "docs" / "benchmarks"
        if not args.no_plots:
            plots = plot_suite(res["runs"], plot_dir)
        argv = ["REALDATA" if a == args.realdata else a for a in sys.argv[1:]]
        command = "gem-occ " + " ".join(argv) if argv[:1] == ["bench"] else "gem-occ bench suite"
        doc.write_text(benchmarks_markdown(res, command=command, plots=plots, base=doc.parent))
    elif not args.no_plots:
        plots = plot_suite(res["runs"], out)
    res["plots"] = [str(p) for p in plots]
    (out / "suite.json").write_text(json.dumps(res, indent=1))
    md = suite_markdown(res)
    (out / "suite.md").write_text(md)
    print(md)
    q = quality_part(res)
    if q is not None:
        print(quality_markdown(q))
    print(f"[suite] {len(res['runs'])} sequences in {res['seconds']:.0f} s; wrote {out}/suite.json, suite.md")
    return 0
