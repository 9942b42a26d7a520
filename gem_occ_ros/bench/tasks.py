"""Sequences spread over workers with ``dask.distributed`` (optional: the ``bench`` extra), or run in-process.

A LocalCluster of ``workers`` single-threaded processes by default, or a running scheduler by address. The
results come back in the order of the jobs.
"""

from __future__ import annotations

import importlib
from typing import Any

from gem_occ_ros.bench.sequences import SequenceSpec, run_sequence
from gem_occ_ros.errors import InputError

__all__ = ["run_jobs"]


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
            print(f"[bench] {spec.key}", flush=True)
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
            print(f"[bench] {r['key']}: {r['seconds']:.0f} s", flush=True)
            results.append(r)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    order = {s.key: i for i, (s, _m) in enumerate(jobs)}
    return sorted(results, key=lambda r: order[r["key"]])
