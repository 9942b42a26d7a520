"""Level-of-detail summaries of inactive submaps: built, marked stale where a submap changes, refreshed.

A submap's summary (``summary.LodSummary``) is the exact dense answer of that submap alone (its compact
Gaussians and free voxels, nothing of its neighbours) on fine samples of ``lod_voxel / sub``, reduced to
``hierarchy.lod_voxel`` voxels. Whatever changes an inactive submap marks it: re-encoding it
(``paging.store_inactive``: leaving the cache, a re-segmentation filing Gaussians into it or moving them
out, coarsening) marks all of it, a glimpse (carving or fusing in place) or filing free voxels marks the box
they change, and gives its content a new token. :func:`refresh` recomputes what is marked (the marked box
only, unless the submap's content outgrew its grid) before a level-of-detail query or a save, and at the
end of every observation with ``lod_refresh: observation``. A summary is never changed once built, so
copies of a memory (the node's read views) share it; what a copy computes goes to a shelf shared with the
memory it was copied from, which takes it at the end of its next observation (same submap, same token).
"""

from __future__ import annotations

import itertools
import time

import numpy as np

from gem_occ_ros.core.query import BoxSums, cell_reach, centre_reach, query_box_with
from gem_occ_ros.core.spatial_hash import key_bounds
from gem_occ_ros.core.store import FIELDS
from gem_occ_ros.hierarchy.state import HierarchyState
from gem_occ_ros.hierarchy.submap import Submap
from gem_occ_ros.hierarchy.summary import LodSummary, sub_cells

__all__ = ["after_observation", "build", "gaussian_reach", "mark", "refresh", "sample_step"]

_TOKENS = itertools.count(1)
"""Tokens of submap contents, unique in the process (so copies of a memory that diverge never share one)."""

FINE_CHUNK = 2_000_000
"""Fine samples evaluated at once while building a summary (bounds the memory of the box sums)."""


def sample_step(s: HierarchyState) -> tuple[int, float]:
    """(fine samples per axis of a summary voxel, their size in m)."""
    v = s.hcfg.lod_voxel
    sub = sub_cells(v, s.cfg.box_sample_resolution)
    return sub, v / sub


def gaussian_reach(s: HierarchyState) -> float:
    """How far (m) past its centre a Gaussian changes a summary's fine samples."""
    return centre_reach(s.cfg) + cell_reach(s.cfg, sample_step(s)[1])


def mark(sm: Submap, lo: np.ndarray | None = None, hi: np.ndarray | None = None) -> None:
    """Mark submap ``sm``'s summary stale in the box [lo, hi] (m), or all of it (no box)."""
    whole = lo is None or hi is None or sm.lod is None or (sm.lod_token != 0 and sm.lod_dirty is None)
    sm.lod_token = next(_TOKENS)
    if whole:
        sm.lod_dirty = None
        return
    box = np.stack([np.asarray(lo, np.float64), np.asarray(hi, np.float64)])
    if sm.lod_dirty is not None:
        box = np.stack([np.minimum(box[0], sm.lod_dirty[0]), np.maximum(box[1], sm.lod_dirty[1])])
    sm.lod_dirty = box


def after_observation(s: HierarchyState) -> None:
    """At the end of an observation: with ``lod_refresh: observation`` recompute every stale summary, else
    only take the ones a copy of this memory (a read view) computed."""
    refresh(s, compute=s.hcfg.lod_refresh == "observation")
    # The shelf keeps what a copy may still take: summaries of content still pending here.
    s.lod_shelf.keep({(i, sm.lod_token) for i, sm in s.submaps.items() if sm.lod_token})


def refresh(s: HierarchyState, *, compute: bool = True) -> None:
    """Make every inactive submap's summary current: one a copy of this memory computed for the same content
    is taken from the shared shelf, the others recomputed where stale (unless not ``compute``). Nothing when
    ``lod_voxel`` is 0."""
    if s.hcfg.lod_voxel <= 0:
        return
    t = time.perf_counter()
    grid = (s.hcfg.lod_voxel, sample_step(s)[0])
    for sid, sm in sorted(s.submaps.items()):
        if sm.active or (sm.lod is not None and not sm.lod_token and (sm.lod.voxel, sm.lod.sub) == grid):
            continue  # current (a summary of another voxel, after a change of the settings, is rebuilt)
        key = (sid, sm.lod_token)
        got = s.lod_shelf.get(key) if sm.lod_token else None
        if got is None and compute:
            got = _recompute(s, sm)
            if sm.lod_token:
                s.lod_shelf.put(key, got)
        if got is not None:
            sm.lod, sm.lod_dirty, sm.lod_token = got, None, 0
    s.lod_ms += (time.perf_counter() - t) * 1e3


def _recompute(s: HierarchyState, sm: Submap) -> LodSummary:
    """The current summary of stale ``sm``: its marked box recomputed on a copy, or all of it."""
    origin, shape = _extent(s, sm)
    sub, _ = sample_step(s)
    lod = sm.lod
    if (
        lod is None
        or sm.lod_dirty is None
        or lod.voxel != s.hcfg.lod_voxel
        or lod.sub != sub
        or not lod.contains(origin, shape)
    ):
        return build(s, sm)
    v = lod.voxel
    top = lod.origin + np.asarray(lod.shape)
    a = np.clip(np.floor(sm.lod_dirty[0] / v).astype(np.int64), lod.origin, top)
    b = np.clip(np.ceil(sm.lod_dirty[1] / v).astype(np.int64), lod.origin, top)
    out = lod.copy()
    if np.all(b > a):
        _compute(s, sm, out, a, b)
    return out


def build(s: HierarchyState, sm: Submap) -> LodSummary:
    """The summary of inactive submap ``sm`` computed from scratch, over the grid its content reaches."""
    origin, shape = _extent(s, sm)
    sub, _ = sample_step(s)
    lod = LodSummary.empty(s.hcfg.lod_voxel, sub, origin, shape)
    if min(shape) > 0:
        _compute(s, sm, lod, origin, origin + np.asarray(shape))
    return lod


def _extent(s: HierarchyState, sm: Submap) -> tuple[np.ndarray, tuple[int, int, int]]:
    """(origin, shape) of the summary voxels that ``sm``'s Gaussians reach and its free voxels cover."""
    los, his = [], []
    g = sm.gaussians
    cb = g.centre_bounds() if g is not None else None
    if g is not None and cb is not None:
        reach = s.cfg.query_cutoff * g.max_sigma + cell_reach(s.cfg, sample_step(s)[1])
        los.append(cb[0] - reach)
        his.append(cb[1] + reach)
    if sm.free is not None and len(sm.free):
        k_lo, k_hi = key_bounds(sm.free.keys)
        los.append(k_lo * sm.free.voxel)
        his.append((k_hi + 1) * sm.free.voxel)
    if not los:
        return np.zeros(3, np.int64), (0, 0, 0)
    v = s.hcfg.lod_voxel
    origin = np.floor(np.min(los, axis=0) / v).astype(np.int64)
    end = np.ceil(np.max(his, axis=0) / v).astype(np.int64)
    n = np.maximum(end - origin, 0)
    return origin, (int(n[0]), int(n[1]), int(n[2]))


def _compute(s: HierarchyState, sm: Submap, lod: LodSummary, a: np.ndarray, b: np.ndarray) -> None:
    """Evaluate the exact dense answer of ``sm`` alone on the fine samples of voxels [a, b) and reduce it
    into ``lod``, a few x-layers of voxels at a time."""
    cfg = s.cfg
    g, free = sm.gaussians, sm.free
    sub, h = lod.sub, lod.voxel / lod.sub
    mc = cfg.free_min_count

    def splat(lo: np.ndarray, fshape: tuple[int, int, int], fres: float, sums: BoxSums) -> None:
        if g is not None:
            g.splat_box(lo, fshape, fres, cfg, sums)

    def free_cells(lo: np.ndarray, fshape: tuple[int, int, int], fres: float) -> np.ndarray:
        out = np.zeros(int(np.prod(fshape)), dtype=bool)
        if free is not None and len(free):
            free.rasterize(lo, fshape, fres, min_count=mc, out=out)
        return out

    n = (b - a).astype(np.int64)
    per_layer = int(n[1] * n[2]) * sub**3
    step = max(1, FINE_CHUNK // max(per_layer, 1))
    n_classes = FIELDS["prob"][0][0]
    for x0 in range(int(a[0]), int(b[0]), step):
        x1 = min(int(b[0]), x0 + step)
        at = np.array([x0, a[1], a[2]], np.int64)
        cn = (x1 - x0, int(n[1]), int(n[2]))
        fshape = (cn[0] * sub, cn[1] * sub, cn[2] * sub)
        r = query_box_with(splat, free_cells, at * lod.voxel, fshape, h, cfg, n_classes=n_classes)
        lod.write(at, cn, state=r.state, label=r.label, p_occ=r.p_occ, label_prob=r.label_prob)
