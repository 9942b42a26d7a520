"""Integration of one observation into the hierarchical memory, and glimpses of inactive submaps.

A frame first re-activates every submap its evidence touches, so revisiting a room fuses into that room's
Gaussians instead of duplicating them. Submaps the frame only glimpses (a few points through a doorway) stay
inactive: their Gaussians are carved by the frame's free space and, with ``fuse_glimpses``, the evidence
falling in them is fused into them in place.
"""

from __future__ import annotations

import dataclasses
import functools
import time

import numpy as np

from gem_occ_ros.core.arrays import column_minmax
from gem_occ_ros.core.evidence import EvidenceBatch
from gem_occ_ros.core.freespace import apply_free_beta, free_space_beta
from gem_occ_ros.core.fusion import fuse_evidence
from gem_occ_ros.core.maintenance import maintain
from gem_occ_ros.core.spatial_hash import pack_keys, unpack_keys
from gem_occ_ros.core.steps import (
    IntegrateStats,
    LiftedObservation,
    apply_free_space,
    fuse_observation,
    lift_observation,
)
from gem_occ_ros.core.store import FIELDS, GaussianStore
from gem_occ_ros.hierarchy import lod
from gem_occ_ros.hierarchy.compact import CompactGaussians
from gem_occ_ros.hierarchy.deferred import Deferred, PendingSegmentation
from gem_occ_ros.hierarchy.paging import (
    activate,
    enforce_budget,
    expired,
    file_free,
    finish_leaving,
    note_visit,
    start_leaving,
)
from gem_occ_ros.hierarchy.resegment import (
    apply_segmentation,
    explored_more,
    finish_reassign,
    resegment,
    segment_from,
    segment_input,
)
from gem_occ_ros.hierarchy.state import HierarchyState
from gem_occ_ros.hierarchy.topology import track_camera
from gem_occ_ros.types import LocalEvidence
from gem_occ_ros.units import NS_PER_S

__all__ = ["carve_inactive", "fuse_inactive", "integrate", "touched"]

CARVE_MARGIN = 0.5
"""m around a frame's cameras and hits within which a glimpsed submap's Gaussians are tested for free space."""


def integrate(s: HierarchyState, evidences: list[LocalEvidence]) -> IntegrateStats:
    """Fuse one observation (all sub-cameras of a group) into the local cache."""
    cfg = s.cfg
    st = IntegrateStats()
    ms = st.ms
    t = time.perf_counter()
    # Submaps chosen to leave on the previous observation leave now; their compaction runs on the worker
    # while this observation is lifted and fused (none of that reads them).
    left = bool(s.leave_next)
    if left:
        start_leaving(s, s.leave_next, background=s.hcfg.worker_thread)
        s.leave_next = ()
    ms["hierarchy"] = _lap(t)
    obs = lift_observation(evidences, cfg, st)

    t = time.perf_counter()
    stamp_ns = round(obs.stamp * NS_PER_S)
    hit, glimpsed = touched(s, evidences, obs.batches)
    if s.leaving is not None and s.leaving.ids & (hit | glimpsed):
        finish_leaving(s, file=False)  # the frame's evidence falls in one: it is needed as stored now
    paged_in = False
    for sid in hit:
        sm = s.submaps.get(sid)
        if sm is None:
            continue
        if not sm.active:
            note_visit(s, sm)
            activate(s, sid)
            paged_in = True
        sm.last_touch = s.frames
        sm.last_update_ns = stamp_ns
    ms["cache"] = _lap(t)

    n_free = len(s.free)
    apply_free_space(s.cache, s.free, obs, cfg, st)
    s.new_free += len(s.free) - n_free
    t = time.perf_counter()
    st.free_updated += carve_inactive(s, glimpsed - hit, obs)
    ms["free_space"] += _lap(t)
    t = time.perf_counter()
    for ev, b in zip(evidences, obs.batches):
        # Bounds of what the active free cache may hold (rays end at the hits).
        cam = np.asarray(ev.T_world_cam, float)[:3, 3]
        lo, hi = column_minmax(b.mu) if len(b) else (cam, cam)
        s.free_lo = np.minimum(s.free_lo, np.minimum(lo, cam) - s.free.voxel)
        s.free_hi = np.maximum(s.free_hi, np.maximum(hi, cam) + s.free.voxel)
    ms["cache"] += _lap(t)

    glimpses = sorted(i for i in glimpsed - hit if i in s.submaps and not s.submaps[i].active)
    if glimpses:
        # A glimpse's surface evidence never goes into the cache (the submap's own Gaussians are not there
        # to be matched, and would get a second layer on their surfaces): fused into the glimpsed submap in
        # place, or dropped.
        own = s.owner(obs.batch.mu)
        if s.hcfg.fuse_glimpses:
            t = time.perf_counter()
            fuse_inactive(s, glimpses, own, obs)
            ms["match_fuse"] = ms.get("match_fuse", 0.0) + _lap(t)
        obs = dataclasses.replace(obs, batch=obs.batch.subset(~np.isin(own, glimpses)))
    fuse_observation(s.cache, obs, cfg, st)
    t = time.perf_counter()
    finish_leaving(s, file=False)
    ms["hierarchy"] += _lap(t)

    s.frames += 1
    t = time.perf_counter()
    _hierarchy_step(s, st, costly=paged_in or left)
    track_camera(s, np.asarray(evidences[0].T_world_cam, float)[:3, 3])
    leaving = expired(s)
    waiting = s.reassign_due or s.maintain_due >= 0 or (s.pending is not None and s.frames >= s.pending.apply_at)
    if leaving and waiting:
        # Steps waiting put a leave off, up to twice the time the submap lingers: the cache stays bounded
        # whatever the periods.
        first = s.submaps[leaving[0]]
        waiting = s.frames - first.last_touch <= 2 * (first.linger or s.hcfg.deactivate_after)
    if leaving and not waiting and (s.frames + 1) % s.hcfg.segment_period != 0:
        # At most ``deactivate_per_frame`` submaps leave (the longest untouched first), at the start of the
        # next observation (not a period one); the others wait in the cache.
        k = s.hcfg.deactivate_per_frame
        s.leave_next = tuple(leaving[:k] if k > 0 else leaving)
    enforce_budget(s)
    lod.after_observation(s)
    ms["hierarchy"] += _lap(t)
    ms["total"] = sum(ms.values())
    st.num_gaussians = s.num_gaussians
    return st


def _hierarchy_step(s: HierarchyState, st: IntegrateStats, *, costly: bool) -> None:
    """The hierarchy's work on an observation, at most one costly step each (``costly``: paging did one).

    A period observation reads the map for a re-segmentation (computed on the worker, or here); cache
    maintenance becomes due every ``mapper.maintenance_period`` observations. On an observation with nothing
    costly yet, one of: apply a pending segmentation due (``segment_lag`` observations after it was read),
    move the Gaussians the last one re-assigned, file free voxels of submaps that left (before maintenance:
    left waiting, they widen the window every query and segmentation reads), the due maintenance.
    What cannot wait runs anyway: a segmentation still pending on the next period observation, a
    maintenance still due when the next one is.
    """
    h, mp = s.hcfg, s.cfg.maintenance_period
    if mp and s.frames % mp == 0:
        if s.maintain_due >= 0:
            _maintain(s, st)
        s.maintain_due = s.frames
    if s.frames == 1:
        resegment(s)
        return
    period = s.frames % h.segment_period == 0
    if s.pending is not None and period:
        _apply_pending(s)
        costly = True
    if period and explored_more(s):
        compute = functools.partial(segment_from, segment_input(s))
        if h.segment_lag == 0:
            apply_segmentation(s, compute())
        else:
            job = Deferred(compute, pool="segment", background=h.worker_thread)
            s.pending = PendingSegmentation(job, apply_at=s.frames + h.segment_lag)
        costly = True
    if costly:
        return
    if s.pending is not None and s.frames >= s.pending.apply_at:
        _apply_pending(s)
    elif s.reassign_due:
        finish_reassign(s)
    elif s.unfiled:
        file_free(s)
    elif s.maintain_due >= 0:
        _maintain(s, st)


def _apply_pending(s: HierarchyState) -> None:
    pending, s.pending = s.pending, None
    if pending is not None:
        apply_segmentation(s, pending.result(), defer_reassign=True)


def _maintain(s: HierarchyState, st: IntegrateStats) -> None:
    # The flat store visits maintenance_budget of all Gaussians per call; the cache holds a share of them, so
    # it gets that share of the budget: each Gaussian is maintained as often as in flat mode.
    s.maintain_due = -1
    total = max(s.num_gaussians, 1)
    budget = max(1, round(s.cfg.maintenance_budget * s.cache.n / total))
    mst = maintain(s.cache, s.cfg, cursor=s.cursor, budget=budget)
    s.cursor, st.merged, st.pruned = mst.cursor, mst.merged, mst.pruned


def touched(
    s: HierarchyState, evidences: list[LocalEvidence], batches: list[EvidenceBatch]
) -> tuple[set[int], set[int]]:
    """(touched, glimpsed): submaps the frame's evidence falls in enough to page them in (hits, points
    along sampled rays, the camera), and every submap holding any of those points."""
    if s.seg is None:
        return set(), set()
    cams = np.array([np.asarray(ev.T_world_cam, float)[:3, 3] for ev in evidences])
    pts = []
    k = s.hcfg.ray_samples
    for cam, b in zip(cams, batches):
        hits = b.mu[::4].astype(np.float64)
        pts.append(hits)
        if k and len(hits):
            f = (np.arange(1, k + 1) / (k + 1))[:, None, None]
            pts.append((cam + f * (hits[::4] - cam)).reshape(-1, 3))
    own = s.owner(np.concatenate(pts)) if pts else np.zeros(0, np.int32)
    ids, counts = np.unique(own, return_counts=True)
    # A glimpse (a few points through a doorway) does not page a room in: its evidence is fused in the
    # cache and filed into the room at the next segmentation, where compaction merges duplicates.
    need = max(1.0, s.hcfg.activate_fraction * len(own))
    out = {int(i) for i, c in zip(ids, counts) if i > 0 and c >= need}
    out.update(int(i) for i in s.owner(cams) if i > 0)
    return out, {int(i) for i in ids if i > 0}


def carve_inactive(s: HierarchyState, ids: set[int], obs: LiftedObservation) -> int:
    """Free-space evidence on inactive submaps the frame only glimpses (not paged in): their Gaussians in
    front of the measured depth lose log-odds as the cache's do (``core.freespace``), in place in the
    compact arrays, so a room seen through a door loses the floaters the flat memory carves."""
    cfg = s.cfg
    if cfg.dl_free <= 0:
        return 0
    changed = 0
    # Only Gaussians between the cameras and what they hit can be carved: the frame's box (+ the spread of a
    # pixel window) bounds the rows decoded.
    pts = [np.asarray(ev.T_world_cam, float)[:3, 3][None] for ev in obs.evidences]
    pts += [b.mu for b in obs.batches if len(b)]
    f_lo, f_hi = column_minmax(np.concatenate(pts))
    f_lo, f_hi = f_lo - CARVE_MARGIN, f_hi + CARVE_MARGIN
    for sid in sorted(ids):
        sm = s.submaps.get(sid)
        if sm is None or sm.gaussians is None or sm.gaussians.offloaded or sm.gaussians.n == 0:
            continue
        if not sm.touches(f_lo, f_hi):
            continue
        view = _BetaView(sm.gaussians, sm.gaussians.rows_in(f_lo, f_hi))
        if view.n == 0:
            continue
        beta = np.zeros(view.n, dtype=np.float64)
        for ev, c in zip(obs.evidences, obs.cleaned):
            free_space_beta(view, ev, cfg, beta=beta, cleaned=c)
        if not np.any(beta >= cfg.free_min_beta):
            continue
        changed += apply_free_beta(view, beta, cfg)
        sm.gaussians.update_evidence(view.logodds, view.free_count, view.rows)
        c_lo, c_hi = column_minmax(view.mu[beta >= cfg.free_min_beta].astype(np.float64))
        r = lod.gaussian_reach(s)
        lod.mark(sm, c_lo - r, c_hi + r)
        s.forget_decoded(sid)
    return changed


def fuse_inactive(s: HierarchyState, ids: list[int], own: np.ndarray, obs: LiftedObservation) -> None:
    """Fuse the evidence falling in inactive submaps the frame only glimpses into those submaps, in place:
    the Gaussians near it are decoded into a scratch store, matched and fused by the core rule, and
    written back with the new ones (re-encoded, x order restored)."""
    cfg = s.cfg
    # Matching looks one hash cell around an evidence point, whose cell may hold a Gaussian a cell away.
    reach = 2.0 * cfg.hash_cell
    for sid in ids:
        sm = s.submaps.get(sid)
        sel = own == sid
        if sm is None or sm.gaussians is None or sm.gaussians.offloaded or not sel.any():
            continue
        part = obs.batch.subset(sel)
        lo, hi = column_minmax(part.mu)
        rows = sm.gaussians.rows_in(lo - reach, hi + reach)
        scratch = GaussianStore.from_arrays(sm.gaussians.decode_fields(tuple(FIELDS), rows), cell_size=cfg.hash_cell)
        n_old = scratch.n
        fuse_evidence(scratch, part, cfg, stamp=obs.stamp)
        fused = scratch.arrays()
        sm.gaussians = sm.gaussians.replaced(
            rows, {k: v[:n_old] for k, v in fused.items()}, {k: v[n_old:] for k, v in fused.items()}
        )
        sm.num_gaussians = sm.gaussians.n
        s.recheck.add(sid)  # fusion moves Gaussians, maybe across the room's boundary
        f_lo, f_hi = column_minmax(scratch.mu.astype(np.float64))
        lod.mark(sm, f_lo - lod.gaussian_reach(s), f_hi + lod.gaussian_reach(s))
        if scratch.n > n_old:
            new = scratch.subset(np.arange(n_old, scratch.n))
            b = new.bounds(sigmas=cfg.query_cutoff)
            if b is not None:
                sm.lo, sm.hi = np.minimum(sm.lo, b[0]), np.maximum(sm.hi, b[1])
            walls = s.wall_ijk(new.mu, new.logodds)
            if len(walls):
                both = np.concatenate([sm.wall_ijk.astype(np.int64), walls.astype(np.int64)])
                sm.wall_ijk = unpack_keys(np.unique(pack_keys(both))).astype(np.int32)
        s.forget_decoded(sid)


class _BetaView:
    """What ``core.freespace`` reads and updates of a store, decoded from an inactive submap's arrays."""

    def __init__(self, g: CompactGaussians, rows: np.ndarray) -> None:
        a = g.decode_fields(("mu", "cov", "logodds", "free_count"), rows)
        self.mu, self.cov = a["mu"], a["cov"]
        self.logodds, self.free_count = a["logodds"], a["free_count"]
        self.rows = rows
        self.n = len(rows)


def _lap(t0: float) -> float:
    return (time.perf_counter() - t0) * 1e3
