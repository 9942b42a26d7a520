"""Paging of the hierarchical memory: submaps into and out of the local cache, and the memory budget.

A submap leaving the cache is compacted (merge / prune of what changed since its last compaction) and
stored as ``CompactGaussians``; its free voxels go from the active free cache into its ``CompactFree``.
Over ``hierarchy.memory_budget_mb``, the longest untouched inactive submaps are offloaded to disk or
coarsened.
"""

from __future__ import annotations

import dataclasses
import functools
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from gem_occ_ros.core.config import CoreConfig
from gem_occ_ros.core.maintenance import maintain
from gem_occ_ros.core.spatial_hash import key_bounds
from gem_occ_ros.core.store import FIELDS, GaussianStore
from gem_occ_ros.hierarchy import lod
from gem_occ_ros.hierarchy.compact import CompactFree, CompactGaussians
from gem_occ_ros.hierarchy.deferred import Compacted, Deferred, Leaving
from gem_occ_ros.hierarchy.state import HierarchyState, wall_set
from gem_occ_ros.hierarchy.submap import Submap, floor_centre

__all__ = [
    "activate",
    "compact_config",
    "compact_leaving",
    "deactivate",
    "encode_inactive",
    "enforce_budget",
    "expired",
    "file_free",
    "finish_leaving",
    "note_visit",
    "put_inactive",
    "start_leaving",
    "store_inactive",
]


def activate(s: HierarchyState, sid: int) -> None:
    """Move inactive submap ``sid`` into the cache: its Gaussians into the cache store, its free voxels into
    the active free cache."""
    sm = s.submaps[sid]
    if sm.gaussians is None:
        return
    if sm.gaussians.n:
        s.cache.append(**sm.gaussians.to_arrays())
    if sm.free is not None and len(sm.free):
        s.free.extend_arrays(sm.free.to_arrays())
        s.free_lo = np.minimum(s.free_lo, sm.lo - s.free.voxel)
        s.free_hi = np.maximum(s.free_hi, sm.hi + s.free.voxel)
    sm.gaussians = None
    sm.free = None
    sm.wall_ijk = np.zeros((0, 3), np.int32)
    lod.mark(sm)
    sm.lod = None  # an active submap is answered exactly: no summary while in the cache


def note_visit(s: HierarchyState, sm: Submap) -> None:
    """Paging hysteresis, on an observation that pages inactive submap ``sm`` back in: back within
    ``deactivate_after_max`` observations of leaving, it lingers twice as long before leaving again (up to
    that); back later, it starts over at ``deactivate_after``."""
    base, top = s.hcfg.deactivate_after, max(s.hcfg.deactivate_after, s.hcfg.deactivate_after_max)
    linger = sm.linger or base
    soon = sm.left_at >= 0 and s.frames - sm.left_at <= top
    sm.linger = min(2 * linger, top) if soon else base


def expired(s: HierarchyState) -> list[int]:
    """Active submaps (not the camera's) untouched for longer than they linger, longest untouched first."""
    out = [
        sid
        for sid in s.active_ids
        if sid != s.current
        and s.frames - s.submaps[sid].last_touch > (s.submaps[sid].linger or s.hcfg.deactivate_after)
    ]
    return sorted(out, key=lambda i: (s.submaps[i].last_touch, i))


def deactivate(s: HierarchyState, *ids: int, file: bool = True) -> None:
    """Move submaps out of the cache (one pass over the cache and the free cache for all of them).

    ``file``: file the active free voxels of inactive submaps now (:func:`file_free`); False leaves them
    in the active free cache (where queries and segmentations read them as well) and sets ``s.unfiled``.
    """
    start_leaving(s, ids, background=False)
    finish_leaving(s, file=file)


def start_leaving(s: HierarchyState, ids: Sequence[int], *, background: bool) -> None:
    """Take submaps ``ids`` out of the cache and start their compaction (on the worker thread when
    ``background``); :func:`finish_leaving` stores them. Nothing else may read them in between."""
    finish_leaving(s, file=False)
    ids = tuple(i for i in ids if i in s.submaps and s.submaps[i].active)
    if not ids:
        return
    own = s.owner(s.cache.mu) if s.cache.n else np.zeros(0, np.int32)
    jobs, gone = [], []
    for sid in ids:
        sm = s.submaps[sid]
        gone.append(np.flatnonzero(own == sid))
        # Copies of its rows: the worker builds their store (hash and all) from them.
        rows = {k: getattr(s.cache, k)[gone[-1]] for k in FIELDS}
        job = functools.partial(
            compact_leaving, rows, compact_config(s) if s.hcfg.compact_on_deactivate else None,
            cell_size=s.cfg.hash_cell,
            stamp=sm.compacted_stamp, lo=sm.lo.copy(), hi=sm.hi.copy(), floor_z=sm.floor_z, cutoff=s.cfg.query_cutoff,
            float16=s.hcfg.float16, wall_min_logodds=s.hcfg.wall_min_logodds, voxel=s.free.voxel,
        )  # fmt: skip
        jobs.append((sid, Deferred(job, pool="compact", background=background)))
    out = np.zeros(s.cache.n, dtype=bool)  # a mask: indices would be sorted and de-duplicated first
    for rows_out in gone:
        out[rows_out] = True
    s.cache.remove(out)
    s.leaving = Leaving(jobs, s.frames)


def finish_leaving(s: HierarchyState, *, file: bool) -> None:
    """Store the submaps :func:`start_leaving` took out of the cache (waits for their compaction); ``file``
    as in :func:`deactivate`."""
    if s.leaving is None:
        return
    leaving, s.leaving = s.leaving, None
    for sid, job in leaving.jobs:
        c = job.result()
        sm = s.submaps[sid]
        sm.lo, sm.hi, sm.compacted_stamp = c.lo, c.hi, c.compacted_stamp
        put_inactive(s, sm, c.gaussians, None, changed=None, wall_ijk=c.wall_ijk)
        sm.left_at = leaving.left_at
        s.events.append(("deactivate", sid, ()))
    if file:
        file_free(s)
    else:
        s.unfiled = True


def compact_leaving(
    rows: dict[str, np.ndarray], ccfg: CoreConfig | None, *, cell_size: float, stamp: float, lo: np.ndarray,
    hi: np.ndarray, floor_z: float, cutoff: float, float16: bool, wall_min_logodds: float, voxel: float,
) -> Compacted:  # fmt: skip
    """A leaving submap's Gaussians (``rows``: copies of their fields) as stored: merged / pruned by ``ccfg``
    (None: not) where they changed since ``stamp``, encoded as :func:`encode_inactive` does (the submap is
    active, so it has no encoding of its own to keep); reads nothing else (safe on another thread)."""
    sub = GaussianStore.from_arrays(rows, cell_size=cell_size)
    if ccfg is not None and sub.n:
        # Only what changed since the submap's last compaction is visited: a room left and re-entered
        # again and again is not merged over and over (each full pass coarsens it a bit more).
        maintain(sub, ccfg, visit=np.flatnonzero(sub.stamp > stamp))
    if sub.n:
        stamp = max(stamp, float(sub.stamp.max()))
    g, lo, hi, walls = encode_inactive(
        sub, lo, hi, floor_z=floor_z, prev=None, cutoff=cutoff, float16=float16,
        wall_min_logodds=wall_min_logodds, voxel=voxel,
    )  # fmt: skip
    return Compacted(g, lo, hi, stamp, walls)


def encode_inactive(
    sub: GaussianStore, lo: np.ndarray, hi: np.ndarray, *, floor_z: float, prev: CompactGaussians | None,
    cutoff: float, float16: bool, wall_min_logodds: float, voxel: float,
) -> tuple[CompactGaussians, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """``sub`` as an inactive submap of bounds [``lo``, ``hi``] holds it: (compact Gaussians, the bounds grown
    by theirs, wall voxels). Encoded on ``prev``'s anchor when there is one and its int16 range allows (the
    Gaussians kept keep their centres exactly), else on the floor centre of the grown bounds; reads nothing
    else (safe on another thread)."""
    b = sub.bounds(sigmas=cutoff)
    if b is not None:
        lo, hi = np.minimum(lo, b[0]), np.maximum(hi, b[1])
    g = None
    if prev is not None:
        g = CompactGaussians.from_store(sub, anchor=prev.anchor, float16=float16)
        if g.float16 != float16:  # beyond the int16 range of that anchor
            g = None
    if g is None:
        g = CompactGaussians.from_store(sub, anchor=floor_centre(lo, hi, floor_z), float16=float16)
    return g, lo, hi, wall_set(sub.mu, sub.logodds, wall_min_logodds, voxel)


def file_free(s: HierarchyState) -> None:
    """Move the active free voxels owned by inactive submaps into their compact free sets (taken out of the
    active free cache one by one: what stays is not re-hashed)."""
    s.unfiled = False
    if s.seg is None or len(s.free) == 0:
        return
    wanted = np.zeros(max(s.submaps, default=0) + 1, dtype=bool)
    wanted[[i for i, sm in s.submaps.items() if not sm.active]] = True
    if not wanted.any():
        return
    # One pass over the table finds the leaving voxels and bounds the staying ones: nothing else extracted.
    slots, own, k_lo, k_hi = s.seg.split_table(s.free.table_keys(), s.free.voxel, s.seg_ids, wanted)
    if len(slots) == 0:
        return
    fa = s.free.entries(slots)
    # Grouped by owner (a stable sort keeps table order within a group).
    order = np.argsort(own, kind="stable")
    fa = {k: v[order] for k, v in fa.items()}
    own = own[order]
    ids, starts = np.unique(own, return_index=True)
    ends = np.append(starts[1:], len(own))
    for o, a, b in zip(ids.tolist(), starts, ends):
        sm = s.submaps[o]
        u, counts, masks = fa["keys"][a:b], fa["counts"][a:b], fa["masks"][a:b]
        i_lo, i_hi = key_bounds(u)
        lod.mark(sm, i_lo * s.free.voxel, (i_hi + 1) * s.free.voxel)
        if sm.free is not None:
            # Voxels seen while active and before (table keys are unique, the union is not): duplicates
            # merge as FreeSpaceCache.extend does (counts add, masks OR).
            u, counts, masks = _union_free(u, counts, masks, sm.free.to_arrays())
        sm.free = CompactFree(u, counts, masks, voxel=s.free.voxel)
        i_lo, i_hi = key_bounds(u)
        sm.lo = np.minimum(sm.lo, i_lo * s.free.voxel)
        sm.hi = np.maximum(sm.hi, (i_hi + 1) * s.free.voxel)
    s.free.remove(fa["keys"])
    if len(s.free):
        s.free_lo, s.free_hi = k_lo * s.free.voxel, (k_hi + 1) * s.free.voxel
    else:
        s.reset_free_bounds(np.zeros(0, np.int64))


def _union_free(
    keys: np.ndarray, counts: np.ndarray, masks: np.ndarray, old: dict[str, np.ndarray]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sorted union of two voxel sets: counts of a voxel in both add, masks OR."""
    k = np.concatenate([keys, old["keys"]])
    order = np.argsort(k, kind="stable")
    k = k[order]
    first = np.flatnonzero(np.concatenate([[True], k[1:] != k[:-1]]))
    c = np.add.reduceat(np.concatenate([counts, old["counts"]]).astype(np.int64)[order], first)
    m = np.bitwise_or.reduceat(np.concatenate([masks, old["masks"]]).astype(np.int64)[order], first)
    return k[first], c, m


def compact_config(s: HierarchyState) -> CoreConfig:
    """The core configuration of a compaction: merge radius and distance scaled by ``compact_merge_scale``."""
    k = s.hcfg.compact_merge_scale
    return dataclasses.replace(
        s.cfg, merge_radius=k * s.cfg.merge_radius, merge_mahalanobis=k * s.cfg.merge_mahalanobis
    )


def store_inactive(
    s: HierarchyState, sm: Submap, sub: GaussianStore, *, changed: tuple[np.ndarray, np.ndarray] | None = None
) -> None:
    """Hold the Gaussians ``sub`` compactly as inactive submap ``sm``'s (bounds and wall voxels updated).

    ``changed``: the box (m) of the centres that differ from what ``sm`` held (added, removed, merged);
    its summary is recomputed around them only. None: all of it.
    """
    prev = sm.gaussians
    g, sm.lo, sm.hi, walls = encode_inactive(
        sub, sm.lo, sm.hi, floor_z=sm.floor_z, prev=prev, cutoff=s.cfg.query_cutoff, float16=s.hcfg.float16,
        wall_min_logodds=s.hcfg.wall_min_logodds, voxel=s.free.voxel,
    )  # fmt: skip
    put_inactive(s, sm, g, prev, changed=changed, wall_ijk=walls)


def put_inactive(
    s: HierarchyState, sm: Submap, g: CompactGaussians, prev: CompactGaussians | None, *,
    changed: tuple[np.ndarray, np.ndarray] | None, wall_ijk: np.ndarray,
) -> None:  # fmt: skip
    """Make ``g`` inactive submap ``sm``'s Gaussians (they were ``prev``), with these wall voxels; its
    summary is recomputed around ``changed`` (all of it when None)."""
    sm.gaussians = g
    sm.num_gaussians = g.n
    sm.wall_ijk = wall_ijk
    # Encoding rounds centres (a few across a boundary of ownership): the next re-segmentation checks it.
    s.recheck.add(sm.id)
    if changed is None or sm.lod is None or prev is None or not np.array_equal(prev.anchor, g.anchor):
        lod.mark(sm)
    else:
        r = lod.gaussian_reach(s)
        lod.mark(sm, changed[0] - r, changed[1] + r)


def enforce_budget(s: HierarchyState) -> None:
    """Offload or coarsen the longest untouched inactive submaps until the memory fits the budget."""
    budget = s.hcfg.memory_budget_mb * 1e6
    if budget <= 0 or s.memory_bytes() <= budget:
        return
    inactive = sorted(
        ((sm, sm.gaussians) for sm in s.submaps.values() if sm.gaussians is not None and not sm.gaussians.offloaded),
        key=lambda pair: pair[0].last_touch,
    )
    for sm, g in inactive:
        if s.memory_bytes() <= budget:
            break
        if s.hcfg.budget_policy == "offload":
            g.offload(_offload_dir(s) / f"submap_{sm.id}.npz")
            s.events.append(("offload", sm.id, ()))
        else:
            store = g.to_store(s.cfg.hash_cell)
            c = s.cfg
            coarse = dataclasses.replace(
                c,
                merge_radius=min(2 * c.merge_radius, 0.5 * c.hash_cell),
                merge_mahalanobis=2 * c.merge_mahalanobis,
                max_sigma=min(2 * c.max_sigma, c.hash_cell / c.query_cutoff),
            )
            maintain(store, coarse, cursor=0, budget=store.n)
            store_inactive(s, sm, store)
            s.events.append(("coarsen", sm.id, ()))


def _offload_dir(s: HierarchyState) -> Path:
    if s.hcfg.offload_dir:
        return Path(s.hcfg.offload_dir)
    if s.offload_tmp is None:
        s.offload_tmp = tempfile.TemporaryDirectory(prefix="gem_occ_submaps_")
    return Path(s.offload_tmp.name)
