"""``gem-occ bench suite``: GEM-Occ, its baselines and ablations, OctoMap and Open3D on fixed simulator seeds.

Sequences (fixed seeds): rooms and buildings, clean and noisy (``bench.sequences.NOISE``: Kinect-like depth
noise, 15 % wrongly labelled image area, 1 cm / 0.3 deg pose noise; ``labels20``: 20 % label flips alone),
rooms of growing length and buildings of growing size for the cost curves. Every sequence is one task for
``dask.distributed`` (a LocalCluster by default, ``--scheduler ADDRESS`` for a running one; ``--workers 0``
runs in this process, without dask). Writes ``suite.json``, ``suite.md`` and plots into ``--out``, and
with ``--realdata`` the 7-Scenes depth-consistency table. ``--quick`` is the subset ``make test`` runs.
"""

from __future__ import annotations

import argparse
import importlib
import json
import platform
import time
from pathlib import Path
from typing import Any

from gem_occ_ros.bench.report import markdown_table, plot_suite
from gem_occ_ros.bench.sequences import SequenceSpec, run_sequence
from gem_occ_ros.errors import InputError
from gem_occ_ros.eval.baselines import ABLATIONS, BASELINES
from gem_occ_ros.eval.peers import peer_status

__all__ = ["FULL", "QUICK", "add_arguments", "main", "run_jobs", "run_suite", "suite_markdown"]

PEERS = ["octomap", "open3d_tsdf"]
MAIN_METHODS = ["gem_occ", *BASELINES, *PEERS]
ALL_METHODS = [*MAIN_METHODS, *(f"ablation:{k}" for k in ABLATIONS)]

QUICK: list[tuple[SequenceSpec, list[str]]] = [
    (SequenceSpec("room", 0, 20, noise="labels20"), ["gem_occ", "per_frame", "pointmap", "octomap"]),
]
"""The quick subset: one room with 20 % label flips, GEM-Occ against the voxel baselines and OctoMap."""

COST = ["gem_occ", "flat", "pointmap", "octomap", "open3d_tsdf"]
FULL: list[tuple[SequenceSpec, list[str]]] = [
    (SequenceSpec("room", 0, 60, 320, 240, "noisy"), ALL_METHODS),
    (SequenceSpec("room", 0, 60, 320, 240, "clean"), MAIN_METHODS),
    (SequenceSpec("room", 1, 60, 160, 120, "labels20"), MAIN_METHODS),
    (SequenceSpec("building", 5, 60, 320, 240, "clean"), MAIN_METHODS),
    (SequenceSpec("room", 3, 150, 160, 120, "noisy"), COST),
    (SequenceSpec("building", 1, 60, 160, 120, "noisy", rooms_per_side=2), COST),
    (SequenceSpec("building", 1, 60, 160, 120, "noisy", rooms_per_side=4), COST),
]
"""The full suite: the first sequence carries the ablations; the 150-frame room the cost-vs-length curve, the
last two buildings (2 and 4 rooms per corridor side) the cost-vs-size curve."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true", help="the small subset (about a minute; make test runs it)")
    parser.add_argument("--out", default="out/bench/suite", help="folder of suite.json, suite.md and the plots")
    parser.add_argument("--workers", type=int, default=2, help="dask LocalCluster workers; 0 = no dask")
    parser.add_argument("--scheduler", default="", help="address of a running dask scheduler (tcp://host:port)")
    parser.add_argument("--realdata", default="", help="real-data folder (../shared/realdata) for the 7-Scenes table")
    parser.add_argument("--no-plots", action="store_true", help="tables and JSON only")


def _distributed() -> Any:
    try:
        return importlib.import_module("distributed")
    except ImportError as exc:
        raise InputError(
            "dask.distributed is not installed: make bench-deps (or pass --workers 0 to run in this process)"
        ) from exc


def run_jobs(jobs: list[tuple[SequenceSpec, list[str]]], *, workers: int, scheduler: str) -> list[dict[str, Any]]:
    """:func:`run_sequence` of every job: on dask workers, or in this process when ``workers`` is 0."""
    results: list[dict[str, Any]] = []
    if workers <= 0 and not scheduler:
        for spec, methods in jobs:
            print(f"[suite] {spec.key}", flush=True)
            results.append(run_sequence(spec, methods))
        return results
    dist = _distributed()
    if scheduler:
        client = dist.Client(scheduler)
        cluster = None
    else:
        # One numba thread pool per worker process: the workers share the machine's cores.
        cluster = dist.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
        client = dist.Client(cluster)
    try:
        futures = [
            client.submit(run_sequence, spec, methods, key=f"suite-{spec.key}", pure=False) for spec, methods in jobs
        ]
        for fut in dist.as_completed(futures):
            r = fut.result()
            print(f"[suite] {r['key']}: {r['seconds']:.0f} s", flush=True)
            results.append(r)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    order = {s.key: i for i, (s, _m) in enumerate(jobs)}
    return sorted(results, key=lambda r: order[r["key"]])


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
        from gem_occ_ros.bench.realdata import seven_scenes

        out["seven_scenes"] = seven_scenes(realdata, ["gem_occ", *PEERS])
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
    rs = res.get("seven_scenes")
    if rs:
        if "skipped" in rs:
            parts.append(f"### 7-Scenes\n\nskipped: {rs['skipped']}")
        else:
            rows = [
                [
                    m["name"],
                    m["share_within"],
                    m["median_error"],
                    m["hit_share"],
                    m["ms_per_frame"],
                    m["hz"],
                    m["memory_mb"],
                ]
                for m in rs["methods"].values()
            ]
            hdr = ["method", "share within 5 cm", "median error (m)", "hit share", "ms/frame", "Hz", "MB"]
            title = f"### 7-Scenes: {rs['integrated']} frames {rs['size']} in, {rs['held_out']} held out"
            parts.append(title + "\n\n" + markdown_table(hdr, rows))
            for k, why in rs["skipped_methods"].items():
                parts.append(f"- skipped {k}: {why}")
    return "\n\n".join(parts) + "\n"


def main(args: argparse.Namespace) -> int:
    jobs = QUICK if args.quick else FULL
    for p in PEERS:
        why = peer_status(p)
        if why:
            print(f"[suite] peer skipped: {why}")
    res = run_suite(jobs, workers=args.workers, scheduler=args.scheduler, realdata=args.realdata)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "suite.json").write_text(json.dumps(res, indent=1))
    md = suite_markdown(res)
    (out / "suite.md").write_text(md)
    if not args.no_plots:
        res["plots"] = [str(p) for p in plot_suite(res["runs"], out)]
    print(md)
    print(f"[suite] {len(res['runs'])} sequences in {res['seconds']:.0f} s; wrote {out}/suite.json, suite.md")
    return 0
