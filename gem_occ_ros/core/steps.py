"""The steps of fusing one observation, shared by the flat Mapper and the hierarchical memory.

One observation (a frame, or all sub-cameras of a pano group) goes: :func:`lift_observation` (cleaned depth
and evidence Gaussians per sub-camera) -> :func:`apply_free_space` (negative evidence on the store as it was,
then rays into the free cache) -> :func:`fuse_observation` (match, fuse, insert). Each step adds its time to
``IntegrateStats.ms``. The caller decides which store and free cache the steps act on (the whole map, or the
hierarchy's local cache) and what runs around them (maintenance, submap bookkeeping).
:func:`integrate_observation` is the three steps with the free cache carved in a second thread meanwhile:
the carve touches only the free cache and evidence, beta, match and fuse only the observation and the store,
so the result is the same.
"""

from __future__ import annotations

import functools
import os
import time
from concurrent.futures import ThreadPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from typing import Any

import numba as nb
import numpy as np

from gem_occ_ros.core.config import CoreConfig
from gem_occ_ros.core.evidence import EvidenceBatch, build_evidence, check_evidence, clean_depth
from gem_occ_ros.core.freespace import FreeSpaceCache, apply_free_beta, free_space_beta
from gem_occ_ros.core.fusion import fuse_evidence
from gem_occ_ros.core.store import GaussianStore
from gem_occ_ros.kernel_threads import set_kernel_threads
from gem_occ_ros.types import LocalEvidence

__all__ = [
    "IntegrateStats",
    "LiftedObservation",
    "apply_free_space",
    "fuse_observation",
    "integrate_observation",
    "lift_observation",
]


@dataclass
class IntegrateStats:
    """What one integrate call did and where its time went (ms)."""

    evidence: int = 0
    matched: int = 0
    updated: int = 0
    inserted: int = 0
    free_updated: int = 0
    free_rays: int = 0
    merged: int = 0
    pruned: int = 0
    num_gaussians: int = 0
    ms: dict[str, float] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class LiftedObservation:
    """One observation's sub-cameras with their cleaned depth and evidence, and all evidence together."""

    evidences: list[LocalEvidence]
    cleaned: list[tuple[np.ndarray, np.ndarray]]
    batches: list[EvidenceBatch]
    batch: EvidenceBatch

    @property
    def stamp(self) -> float:
        return float(self.evidences[0].stamp)


def lift_observation(evidences: list[LocalEvidence], cfg: CoreConfig, st: IntegrateStats) -> LiftedObservation:
    """Clean each sub-camera's depth once (shared by evidence, free-space beta and rays) and build evidence."""
    t = time.perf_counter()
    cleaned = [clean_depth(ev, cfg) for ev in evidences]
    batches = [build_evidence(ev, cfg, cleaned=c) for ev, c in zip(evidences, cleaned)]
    lifted = LiftedObservation(evidences, cleaned, batches, EvidenceBatch.concatenate(batches))
    st.ms["evidence"] = st.ms.get("evidence", 0.0) + _lap(t)
    return lifted


def apply_free_space(
    store: GaussianStore, free: FreeSpaceCache, obs: LiftedObservation, cfg: CoreConfig, st: IntegrateStats
) -> None:
    """Free-space evidence of the observation: beta (max over sub-cameras) on ``store``, rays into ``free``."""
    t = time.perf_counter()
    _free_beta(store, obs, cfg, st)
    st.free_rays += _carve(free, obs.evidences, obs.cleaned, cfg)
    st.ms["free_space"] = st.ms.get("free_space", 0.0) + _lap(t)


def integrate_observation(
    store: GaussianStore, free: FreeSpaceCache, evidences: list[LocalEvidence], cfg: CoreConfig, st: IntegrateStats
) -> LiftedObservation:
    """:func:`lift_observation`, :func:`apply_free_space` and :func:`fuse_observation` in one, the free cache
    carved in a second thread from the moment the depth is cleaned.

    ``ms["free_space"]`` is the beta update plus the wait for the carve after fusion (the part of the carve
    the other steps did not hide), so the stages still add up to the wall time.
    """
    t = time.perf_counter()
    # Reject malformed evidence before the free cache is touched, as the sequential steps do.
    for ev in evidences:
        check_evidence(ev)
    cleaned = [clean_depth(ev, cfg) for ev in evidences]
    carve = _carver(os.getpid()).submit(_carve_with_threads, free, evidences, cleaned, cfg, nb.get_num_threads())
    try:
        batches = [build_evidence(ev, cfg, cleaned=c) for ev, c in zip(evidences, cleaned)]
        obs = LiftedObservation(evidences, cleaned, batches, EvidenceBatch.concatenate(batches))
        st.ms["evidence"] = st.ms.get("evidence", 0.0) + _lap(t)
        t = time.perf_counter()
        _free_beta(store, obs, cfg, st)
        st.ms["free_space"] = st.ms.get("free_space", 0.0) + _lap(t)
        fuse_observation(store, obs, cfg, st)
    finally:
        t = time.perf_counter()
        wait([carve])
        st.ms["free_space"] = st.ms.get("free_space", 0.0) + _lap(t)
    st.free_rays += carve.result()
    return obs


def _free_beta(store: GaussianStore, obs: LiftedObservation, cfg: CoreConfig, st: IntegrateStats) -> None:
    if store.n and cfg.dl_free > 0:
        beta = np.zeros(store.n, dtype=np.float64)
        for ev, c in zip(obs.evidences, obs.cleaned):
            free_space_beta(store, ev, cfg, beta=beta, cleaned=c)
        st.free_updated += apply_free_beta(store, beta, cfg)


def _carve(
    free: FreeSpaceCache, evidences: list[LocalEvidence], cleaned: list[tuple[np.ndarray, np.ndarray]], cfg: CoreConfig
) -> int:
    return sum(free.integrate(ev, cfg, cleaned=c) for ev, c in zip(evidences, cleaned))


def _carve_with_threads(
    free: FreeSpaceCache,
    evidences: list[LocalEvidence],
    cleaned: list[tuple[np.ndarray, np.ndarray]],
    cfg: CoreConfig,
    threads: int,
) -> int:
    set_kernel_threads(threads)  # numba keeps the count per calling thread: the carve uses the caller's
    return _carve(free, evidences, cleaned, cfg)


@functools.cache
def _carver(pid: int) -> ThreadPoolExecutor:
    # One worker per process (keyed by pid: a forked child does not inherit the parent's thread).
    return ThreadPoolExecutor(max_workers=1, thread_name_prefix="gem-occ-carve")


def fuse_observation(store: GaussianStore, obs: LiftedObservation, cfg: CoreConfig, st: IntegrateStats) -> None:
    """Match, fuse and insert the observation's evidence into ``store``."""
    t = time.perf_counter()
    fs = fuse_evidence(store, obs.batch, cfg, stamp=obs.stamp)
    st.evidence, st.matched, st.updated, st.inserted = fs.evidence, fs.matched, fs.updated, fs.inserted
    st.ms["match_fuse"] = st.ms.get("match_fuse", 0.0) + _lap(t)


def _lap(t0: float) -> float:
    return (time.perf_counter() - t0) * 1e3
