"""Queries of the hierarchical memory: points, dense boxes streamed tile by tile, bounds and centres.

Every query visits the whole building: the cache in place and every inactive submap whose bounds (grown by
``hierarchy.query_margin``) meet the query, so the answer is that of one store holding all Gaussians.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from gem_occ_ros.core.arrays import column_minmax, in_box
from gem_occ_ros.core.query import (
    BoxSums,
    FreeFn,
    SplatFn,
    accumulate_box_sums,
    accumulate_point_sums,
    box_shape,
    cell_reach,
    centre_reach,
    check_points,
    finish_sums,
    point_sums,
    query_box_with,
    query_points,
)
from gem_occ_ros.core.store import FIELDS, GaussianStore
from gem_occ_ros.hierarchy.compact import CompactFree, CompactGaussians
from gem_occ_ros.hierarchy.state import HierarchyState
from gem_occ_ros.hierarchy.submap import Submap
from gem_occ_ros.labels import STATE_FREE, STATE_OCCUPIED, STATE_UNKNOWN
from gem_occ_ros.types import QueryResult

__all__ = [
    "bounds",
    "cache_rows",
    "centres_in_box",
    "chunks",
    "decoded",
    "empty_result",
    "free_sources",
    "iter_box",
    "query",
    "query_box",
    "splat_sources",
    "tiles",
    "window",
    "with_free",
]

LRU_GAUSSIANS = 400_000
"""Decoded Gaussians kept for point queries of inactive submaps (~47 MB at most; not in memory_bytes)."""

TILE = 128
"""Cells per side of a dense-query tile (at most 2M cells evaluated at once)."""


def empty_result(n: int) -> QueryResult:
    """``n`` UNKNOWN answers."""
    return QueryResult(
        state=np.full(n, STATE_UNKNOWN, np.uint8),
        label=np.zeros(n, np.uint8),
        p_occ=np.zeros(n, np.float32),
        label_prob=np.zeros(n, np.float32),
    )


def query(s: HierarchyState, points: np.ndarray) -> QueryResult:
    """State, label, P_occ and label probability at (N, 3) points; visits only submaps near them."""
    pts = check_points(points)
    if len(pts) == 0:
        return query_points(s.cache, s.free, pts, s.cfg)
    near = [sm for sm in s.submaps.values() if not sm.active and _any_inside(s, pts, sm)]
    if not near:
        # Only the cache can contribute: query it in place, no copy.
        return query_points(s.cache, s.free, pts, s.cfg)
    return with_free(s, _query_accumulated(s, pts, near), pts)


def _query_accumulated(s: HierarchyState, pts: np.ndarray, near: list[Submap]) -> QueryResult:
    """Point query summed store by store (the cache in place, each near inactive submap from a small LRU
    of decoded stores): the same sums as one combined store, without building it per call."""
    pts = np.ascontiguousarray(pts)
    n = len(pts)
    sums = point_sums(n, FIELDS["prob"][0][0])
    m = s.hcfg.query_margin
    stores = [decoded(s, sm) for sm in near]
    accumulate_point_sums(s.cache, pts, np.arange(n), s.cfg, sums)
    for sm, store in zip(near, stores):
        accumulate_point_sums(store, pts, np.flatnonzero(in_box(pts, sm.lo - m, sm.hi + m)), s.cfg, sums)
    state, label, p_occ, lprob = finish_sums(sums, np.zeros(n, bool), s.cfg.tau_occ)
    return QueryResult(state=state, label=label, p_occ=p_occ, label_prob=lprob)


def decoded(s: HierarchyState, sm: Submap) -> GaussianStore:
    """Decoded store of inactive submap ``sm``, kept in a small LRU (keyed by its compact arrays object)."""
    g = sm.gaussians
    if g is None:
        raise ValueError(f"submap {sm.id} is active: its Gaussians are in the cache")
    lru = s.decoded
    key = (sm.id, id(g))
    st = lru.pop(key, None)
    if st is None or st[0] is not g:
        st = (g, g.to_store(s.cfg.hash_cell))
    lru[key] = st
    while sum(v[1].n for v in lru.values()) > LRU_GAUSSIANS and len(lru) > 1:
        lru.pop(next(iter(lru)))
    return st[1]


def with_free(s: HierarchyState, r: QueryResult, pts: np.ndarray) -> QueryResult:
    """Set FREE where the free space (active cache and inactive submaps near) says so."""
    lo, hi = column_minmax(pts)
    free = np.zeros(len(pts), dtype=bool)
    mc = s.cfg.free_min_count
    free |= s.free.is_free(pts, min_count=mc)
    for sm in s.submaps.values():
        if sm.free is None:
            continue
        if sm.touches(lo, hi, margin=s.hcfg.query_margin):
            m = s.hcfg.query_margin
            near = in_box(pts, sm.lo - m, sm.hi + m)
            if near.any():
                free[near] |= sm.free.is_free(pts[near], min_count=mc)
    occ = r.state == STATE_OCCUPIED
    r.state = np.where(occ, STATE_OCCUPIED, np.where(free, STATE_FREE, STATE_UNKNOWN)).astype(np.uint8)
    return r


def _any_inside(s: HierarchyState, pts: np.ndarray, sm: Submap) -> bool:
    m = s.hcfg.query_margin
    if not sm.touches(*column_minmax(pts), margin=m):
        return False
    return bool(np.any(in_box(pts, sm.lo - m, sm.hi + m)))


def iter_box(
    s: HierarchyState, bbox_min: np.ndarray, bbox_max: np.ndarray, resolution: float
) -> Iterator[tuple[np.ndarray, tuple[int, int, int], QueryResult]]:
    """Stream a dense box submap by submap: (first cell index (3,), chunk shape, result) per chunk.

    The box is cut into disjoint tiles; tiles meeting no submap's bounds (nor the local window) are
    skipped, the others trimmed to the submaps they meet, so cells outside every submap are never
    evaluated (they are UNKNOWN) and no global tensor is built. A chunk's cells are exact: every
    Gaussian and free voxel that reaches them, from whichever submap, takes part — the cache's rows in
    place, inactive submaps from their compact arrays (``CompactGaussians.splat_box``), free space
    rasterized from the active table and the submaps' sorted voxels.
    """
    shape = box_shape(bbox_min, bbox_max, resolution)
    bmin = np.asarray(bbox_min, dtype=np.float64).reshape(3)
    res = float(resolution)
    m = s.hcfg.query_margin
    submaps = [sm for _, sm in sorted(s.submaps.items())]
    n_classes = FIELDS["prob"][0][0]
    # Gaussians reach farther in a box query (cell-widened covariances), at most by that of its sample cells.
    widen = cell_reach(s.cfg, min(res, s.cfg.box_sample_resolution))
    reach = max(m, centre_reach(s.cfg)) + widen  # of cache rows, selected by centre
    for a, b in tiles(bmin, shape, res, chunks(s)):
        c_lo = bmin + a * res
        c_hi = bmin + b * res
        cshape = (int(b[0] - a[0]), int(b[1] - a[1]), int(b[2] - a[2]))
        rows = cache_rows(s, c_lo - reach, c_hi + reach)
        g_m = m + widen
        subs = [sm.gaussians for sm in submaps if sm.gaussians is not None and sm.touches(c_lo, c_hi, margin=g_m)]
        frees = [sm.free for sm in submaps if sm.free is not None and sm.touches(c_lo, c_hi, margin=m)]
        with_active_free = bool(len(s.free)) and _meets(s.free_lo, s.free_hi, c_lo, c_hi)
        r = query_box_with(
            splat_sources(s, rows, subs), free_sources(s, frees, with_active_free), c_lo, cshape, res, s.cfg,
            n_classes=n_classes,
        )  # fmt: skip
        yield a, cshape, r


def splat_sources(s: HierarchyState, rows: np.ndarray, subs: list[CompactGaussians]) -> SplatFn:
    """The Gaussians of one chunk, added into a box's sums: the cache's ``rows``, then each compact submap."""

    def splat(lo: np.ndarray, fshape: tuple[int, int, int], fres: float, sums: BoxSums) -> None:
        if len(rows):
            accumulate_box_sums(s.cache, lo, fshape, fres, s.cfg, sums, idx=rows)
        for g in subs:
            g.splat_box(lo, fshape, fres, s.cfg, sums)

    return splat


def free_sources(s: HierarchyState, frees: list[CompactFree], active: bool) -> FreeFn:
    """The free cells of one chunk: the active table (when it may reach the chunk) and each submap's voxels."""

    def free_cells(lo: np.ndarray, fshape: tuple[int, int, int], fres: float) -> np.ndarray:
        out = np.zeros(int(np.prod(fshape)), dtype=bool)
        mc = s.cfg.free_min_count
        if active:
            s.free.rasterize(lo, fshape, fres, min_count=mc, out=out)
        for f in frees:
            f.rasterize(lo, fshape, fres, min_count=mc, out=out)
        return out

    return free_cells


def cache_rows(s: HierarchyState, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Rows of the cache whose centre lies in [lo, hi]."""
    if s.cache.n == 0:
        return np.zeros(0, np.int64)
    return np.flatnonzero(in_box(s.cache.mu, lo, hi))


def tiles(
    bmin: np.ndarray,
    shape: tuple[int, int, int],
    res: float,
    chunks: list[tuple[np.ndarray, np.ndarray]],
    *,
    size: int = TILE,
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Disjoint tiles of the box grid (cell index ranges [a, b)) cut to the chunks they meet.

    Tiles of at most ``size`` cells a side are evaluated once each; a tile meeting no chunk (no submap,
    no cache) is skipped, and a tile is trimmed to the bounding box of the chunks it meets.
    """
    if not chunks:
        return
    c_lo = np.array([c[0] for c in chunks])
    c_hi = np.array([c[1] for c in chunks])
    n = np.asarray(shape)
    for ti in range(0, n[0], size):
        for tj in range(0, n[1], size):
            for tk in range(0, n[2], size):
                a = np.array([ti, tj, tk])
                b = np.minimum(a + size, n)
                t_lo, t_hi = bmin + a * res, bmin + b * res
                meet = np.all(c_lo <= t_hi, axis=1) & np.all(c_hi >= t_lo, axis=1)
                if not meet.any():
                    continue
                u_lo = np.maximum(c_lo[meet].min(axis=0), t_lo)
                u_hi = np.minimum(c_hi[meet].max(axis=0), t_hi)
                a2 = np.clip(np.floor((u_lo - bmin) / res).astype(int), a, b)
                b2 = np.clip(np.ceil((u_hi - bmin) / res).astype(int), a, b)
                if np.all(b2 > a2):
                    yield a2, b2


def window(s: HierarchyState) -> tuple[np.ndarray, np.ndarray] | None:
    """The local window, padded: the box of the cache's Gaussians and the active free space (all that active
    submaps hold); None when both are empty."""
    m = s.hcfg.query_margin
    lo, hi = s.free_lo.copy(), s.free_hi.copy()
    if s.cache.n:
        c_lo, c_hi = column_minmax(s.cache.mu)
        lo, hi = np.minimum(lo, c_lo), np.maximum(hi, c_hi)
    if np.all(hi >= lo):
        return lo - m, hi + m
    return None


def chunks(s: HierarchyState) -> list[tuple[np.ndarray, np.ndarray]]:
    """Boxes to evaluate, padded: the local window (:func:`window`) and each inactive submap's bounds (its
    Gaussians and free voxels)."""
    m = s.hcfg.query_margin
    win = window(s)
    out = [] if win is None else [win]
    for _, sm in sorted(s.submaps.items()):
        if sm.active:
            continue
        out.append((np.asarray(sm.lo, float) - m, np.asarray(sm.hi, float) + m))
    return out


def query_box(
    s: HierarchyState, bbox_min: np.ndarray, bbox_max: np.ndarray, resolution: float
) -> tuple[tuple[int, int, int], QueryResult]:
    """Dense query with the contract's layout (flat index (i*ny + j)*nz + k), assembled from chunks."""
    shape = box_shape(bbox_min, bbox_max, resolution)
    nx, ny, nz = shape
    out = empty_result(nx * ny * nz)
    grids = [a.reshape(shape) for a in (out.state, out.label, out.p_occ, out.label_prob)]
    for a, cshape, r in iter_box(s, bbox_min, bbox_max, resolution):
        sl = tuple(slice(int(a[d]), int(a[d]) + cshape[d]) for d in range(3))
        for g, v in zip(grids, (r.state, r.label, r.p_occ, r.label_prob)):
            g[sl] = v.reshape(cshape)
    return shape, out


def bounds(s: HierarchyState, *, sigmas: float = 1.0) -> tuple[np.ndarray, np.ndarray] | None:
    """Union of the local cache's bounds and every submap's bounds; None while empty."""
    boxes = [s.cache.bounds(sigmas=sigmas)]
    boxes += [(sm.lo, sm.hi) for sm in s.submaps.values() if np.all(sm.hi >= sm.lo)]
    found = [b for b in boxes if b is not None]
    if not found:
        return None
    return np.min([b[0] for b in found], axis=0), np.max([b[1] for b in found], axis=0)


def centres_in_box(s: HierarchyState, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Centres in [lo, hi) from the local cache and every inactive submap whose bounds touch the box."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    parts = [s.cache.mu.astype(np.float64)]
    for sm in s.submaps.values():
        if sm.gaussians is not None and sm.touches(lo, hi):
            parts.append(sm.gaussians.select(lo, hi, fields=("mu",))["mu"].astype(np.float64))
    mu = np.concatenate(parts)
    return mu[np.all((mu >= lo) & (mu < hi), axis=1)]


def _meets(a_lo: np.ndarray, a_hi: np.ndarray, b_lo: np.ndarray, b_hi: np.ndarray) -> bool:
    return bool(np.all(a_lo <= b_hi) and np.all(a_hi >= b_lo))
