"""HierarchicalMemory: local cache + room-level submaps + building graph, with the Mapper's memory operations.

Where the Gaussians are:

- the **local cache** is one GaussianStore holding the Gaussians of the active submaps (those the current
  evidence touches) and Gaussians not yet assigned to a room; fusion, free-space updates and maintenance
  run on it only;
- an **inactive submap** holds its Gaussians compactly (``CompactGaussians``), compacted by merge / prune
  when it left the cache, possibly offloaded to disk under a memory budget.

Every Gaussian is in exactly one place. Which submap owns a point is decided by the latest room
segmentation of the map (``segmentation.segment_rooms``); submap ids are carried over between
segmentations by the overlap of their free space, which also detects splits and merges (rule in
``docs/hierarchy.md``). A frame first re-activates every submap its evidence touches, so revisiting a room
fuses into that room's Gaussians instead of duplicating them.

Free space is partitioned the same way: the active free cache (a ``FreeSpaceCache``) covers the local
window, an inactive submap keeps its free voxels as sorted compact arrays (``CompactFree``).
"""

from __future__ import annotations

import dataclasses
import itertools
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from gem_occ_ros.core.arrays import column_minmax, in_box
from gem_occ_ros.core.evidence import EvidenceBatch
from gem_occ_ros.core.freespace import FreeSpaceCache, apply_free_beta, free_space_beta
from gem_occ_ros.core.fusion import fuse_evidence
from gem_occ_ros.core.maintenance import maintain
from gem_occ_ros.core.query import (
    accumulate_box_sums,
    accumulate_point_sums,
    box_shape,
    centre_reach,
    check_points,
    finish_sums,
    point_sums,
    query_box_with,
    query_points,
)
from gem_occ_ros.core.spatial_hash import pack_keys, unpack_keys
from gem_occ_ros.core.steps import IntegrateStats, apply_free_space, fuse_observation, lift_observation
from gem_occ_ros.core.store import FIELDS, GaussianStore
from gem_occ_ros.errors import InputError, MapFormatError
from gem_occ_ros.hierarchy.compact import CompactFree, CompactGaussians
from gem_occ_ros.hierarchy.graph import BuildingGraph, GraphEdge, SubmapNode
from gem_occ_ros.hierarchy.segmentation import Segmentation, segment_rooms
from gem_occ_ros.hierarchy.submap import Submap
from gem_occ_ros.labels import STATE_FREE, STATE_OCCUPIED, STATE_UNKNOWN
from gem_occ_ros.types import LocalEvidence, QueryResult

__all__ = ["HierarchicalMemory", "Scope"]

Scope = str | int | None
"""Query scope: None or ``"building"`` (everything), ``"local"`` (the local cache), or a submap id."""


def _empty_result(n: int) -> QueryResult:
    return QueryResult(
        state=np.full(n, STATE_UNKNOWN, np.uint8),
        label=np.zeros(n, np.uint8),
        p_occ=np.zeros(n, np.float32),
        label_prob=np.zeros(n, np.float32),
    )


class HierarchicalMemory:
    """The hierarchical GEM-Occ memory (local cache, room submaps, building graph).

    Offers the operations of the Mapper's flat memory: ``integrate``, ``maintain``, ``query``, ``query_box``,
    ``memory_bytes``, ``reset`` and ``state`` / ``from_state`` for saving.

    Args:
        config: The full MapperConfig (sections ``mapper`` and ``hierarchy`` are used).
    """

    def __init__(self, config: Any) -> None:
        self.config = config
        self.cfg = config.mapper
        self.hcfg = config.hierarchy
        self._tmpdir: tempfile.TemporaryDirectory | None = None
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the whole map."""
        self.cache = GaussianStore(self.cfg.hash_cell)
        self.free = FreeSpaceCache(self.cfg.free_voxel)
        self.submaps: dict[int, Submap] = {}
        self.edges: dict[tuple[int, int], GraphEdge] = {}
        self.seg: Segmentation | None = None
        self._pending: Segmentation | None = None  # computed, applied on the next observation
        self._lru: dict[tuple[int, int], tuple[CompactGaussians, GaussianStore]] = {}
        self.seg_ids = np.zeros(1, dtype=np.int32)  # segmentation label -> submap id (0 = none)
        self.region_keys = np.zeros(0, dtype=np.int64)
        self.region_ids = np.zeros(0, dtype=np.int32)
        self.frames = 0
        self._new_free = 0  # free voxels the cache gained since the last segmentation
        self.current = 0
        self._cursor = 0
        self._next_id = 1
        self._last_cam: np.ndarray | None = None
        self._free_lo, self._free_hi = np.full(3, np.inf), np.full(3, -np.inf)
        self.events: list[tuple[str, int, tuple[int, ...]]] = []

    @property
    def num_gaussians(self) -> int:
        return self.cache.n + sum(s.gaussians.n for s in self.submaps.values() if s.gaussians is not None)

    @property
    def active_ids(self) -> list[int]:
        return sorted(i for i, s in self.submaps.items() if s.active)

    def memory_bytes(self) -> int:
        """Resident bytes: cache store, compact submaps, free cache and the segmentation bookkeeping."""
        b = self.cache.memory_bytes() + self.free.memory_bytes()
        b += sum(s.memory_bytes() for s in self.submaps.values())
        b += self.region_keys.nbytes + self.region_ids.nbytes
        if self.seg is not None:
            b += self.seg.owner.nbytes
        return int(b)

    def explored_area(self) -> float:
        """Floor area (m^2) of the observed free space, summed over submaps."""
        return float(sum(s.area for s in self.submaps.values()))

    def stats(self) -> dict[str, Any]:
        area = self.explored_area()
        mem = self.memory_bytes()
        return {
            "submaps": len(self.submaps),
            "active_submaps": len(self.active_ids),
            "cache_gaussians": self.cache.n,
            "num_gaussians": self.num_gaussians,
            "edges": len(self.edges),
            "explored_area_m2": area,
            "memory_bytes": mem,
            "mb_per_m2": mem / 1e6 / area if area > 0 else 0.0,
            "offloaded_submaps": sum(
                1 for s in self.submaps.values() if s.gaussians is not None and s.gaussians.offloaded
            ),
        }

    # ------------------------------------------------------------------ ownership
    def owner(self, points: np.ndarray) -> np.ndarray:
        """Submap id owning each (N, 3) point by the latest segmentation (0 = none yet)."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if self.seg is None or len(pts) == 0:
            return np.zeros(len(pts), dtype=np.int32)
        lab = self.seg.lookup(pts)
        return self.seg_ids[np.minimum(lab, len(self.seg_ids) - 1)]

    # ------------------------------------------------------------------ integration
    def integrate(self, evidences: list[LocalEvidence]) -> Any:
        """Fuse one observation (all sub-cameras of a group) into the local cache; returns IntegrateStats."""
        cfg = self.cfg
        st = IntegrateStats()
        ms = st.ms
        obs = lift_observation(evidences, cfg, st)

        t = time.perf_counter()
        stamp_ns = round(obs.stamp * 1e9)
        touched, glimpsed = self._touched(evidences, obs.batches)
        for sid in touched:
            sm = self.submaps.get(sid)
            if sm is None:
                continue
            if not sm.active:
                self._activate(sid)
            sm.last_touch = self.frames
            sm.last_update_ns = stamp_ns
        ms["cache"] = _lap(t)

        n_free = len(self.free)
        apply_free_space(self.cache, self.free, obs, cfg, st)
        self._new_free += len(self.free) - n_free
        t = time.perf_counter()
        st.free_updated += self._carve_inactive(glimpsed - touched, obs)
        ms["free_space"] += _lap(t)
        t = time.perf_counter()
        for ev, b in zip(evidences, obs.batches):
            # Bounds of what the active free cache may hold (rays end at the hits).
            cam = np.asarray(ev.T_world_cam, float)[:3, 3]
            lo, hi = column_minmax(b.mu) if len(b) else (cam, cam)
            self._free_lo = np.minimum(self._free_lo, np.minimum(lo, cam) - self.free.voxel)
            self._free_hi = np.maximum(self._free_hi, np.maximum(hi, cam) + self.free.voxel)
        ms["cache"] += _lap(t)

        glimpses = sorted(i for i in glimpsed - touched if i in self.submaps and not self.submaps[i].active)
        if glimpses:
            # A glimpse's surface evidence never goes into the cache (the submap's own Gaussians are not there
            # to be matched, and would get a second layer on their surfaces): fused into the glimpsed submap in
            # place, or dropped.
            own = self.owner(obs.batch.mu)
            if self.hcfg.fuse_glimpses:
                t = time.perf_counter()
                self._fuse_inactive(glimpses, own, obs)
                ms["match_fuse"] = ms.get("match_fuse", 0.0) + _lap(t)
            obs = dataclasses.replace(obs, batch=obs.batch.subset(~np.isin(own, glimpses)))
        fuse_observation(self.cache, obs, cfg, st)

        self.frames += 1
        t = time.perf_counter()
        if cfg.maintenance_period and self.frames % cfg.maintenance_period == 0:
            # The flat store visits maintenance_budget of all Gaussians per call; the cache holds a share of
            # them, so it gets that share of the budget: each Gaussian is maintained as often as in flat mode.
            total = max(self.num_gaussians, 1)
            budget = max(1, round(cfg.maintenance_budget * self.cache.n / total))
            mst = maintain(self.cache, cfg, cursor=self._cursor, budget=budget)
            self._cursor, st.merged, st.pruned = mst.cursor, mst.merged, mst.pruned
        ms["maintenance"] = _lap(t)

        t = time.perf_counter()
        # The re-segmentation is split over two observations (bounded work per frame): the segmentation is
        # computed on a period observation and applied (ids, reassignment, edges) on the next one.
        reseg = self._pending is not None
        if reseg:
            self._apply_segmentation(self._pending)
            self._pending = None
        if self.frames == 1:
            self.resegment()
            reseg = True
        elif self.frames % self.hcfg.segment_period == 0 and self._explored_more():
            self._pending = self._segment()
            reseg = True
        self._track_camera(np.asarray(evidences[0].T_world_cam, float)[:3, 3], stamp_ns)
        expired = sorted(
            (
                sid
                for sid in self.active_ids
                if self.frames - self.submaps[sid].last_touch > self.hcfg.deactivate_after and sid != self.current
            ),
            key=lambda i: (self.submaps[i].last_touch, i),
        )
        # Bounded work per frame: no deactivation on a re-segmentation frame, and at most
        # ``deactivate_per_frame`` submaps (the longest untouched first); the others wait a frame in the cache.
        if not reseg and expired:
            k = self.hcfg.deactivate_per_frame
            self._deactivate(*(expired[:k] if k > 0 else expired))
        self._enforce_budget()
        ms["hierarchy"] = _lap(t)
        ms["total"] = sum(ms.values())
        st.num_gaussians = self.num_gaussians
        return st

    def _explored_more(self) -> bool:
        """Whether the cache's free space grew by ``segment_min_growth`` since the last segmentation."""
        share = self.hcfg.segment_min_growth
        return share <= 0 or (self._new_free > 0 and self._new_free >= share * len(self.free))

    def _touched(self, evidences: list[LocalEvidence], batches: list[EvidenceBatch]) -> tuple[set[int], set[int]]:
        """(touched, glimpsed): submaps the frame's evidence falls in enough to page them in (hits, points
        along sampled rays, the camera), and every submap holding any of those points."""
        if self.seg is None:
            return set(), set()
        cams = np.array([np.asarray(ev.T_world_cam, float)[:3, 3] for ev in evidences])
        pts = []
        k = self.hcfg.ray_samples
        for cam, b in zip(cams, batches):
            hits = b.mu[::4].astype(np.float64)
            pts.append(hits)
            if k and len(hits):
                f = (np.arange(1, k + 1) / (k + 1))[:, None, None]
                pts.append((cam + f * (hits[::4] - cam)).reshape(-1, 3))
        own = self.owner(np.concatenate(pts)) if pts else np.zeros(0, np.int32)
        ids, counts = np.unique(own, return_counts=True)
        # A glimpse (a few points through a doorway) does not page a room in: its evidence is fused in the
        # cache and filed into the room at the next segmentation, where compaction merges duplicates.
        need = max(1.0, self.hcfg.activate_fraction * len(own))
        out = {int(i) for i, c in zip(ids, counts) if i > 0 and c >= need}
        out.update(int(i) for i in self.owner(cams) if i > 0)
        return out, {int(i) for i in ids if i > 0}

    def _carve_inactive(self, ids: set[int], obs: Any) -> int:
        """Free-space evidence on inactive submaps the frame only glimpses (not paged in): their Gaussians in
        front of the measured depth lose log-odds as the cache's do (``core.freespace``), in place in the
        compact arrays. Without it a room seen through a door kept every floater the flat memory carves."""
        cfg = self.cfg
        if cfg.dl_free <= 0:
            return 0
        changed = 0
        # Only Gaussians between the cameras and what they hit can be carved: the frame's box (+ the spread of a
        # pixel window) bounds the rows decoded.
        pts = [np.asarray(ev.T_world_cam, float)[:3, 3][None] for ev in obs.evidences]
        pts += [b.mu for b in obs.batches if len(b)]
        f_lo, f_hi = column_minmax(np.concatenate(pts))
        f_lo, f_hi = f_lo - _CARVE_MARGIN, f_hi + _CARVE_MARGIN
        for sid in sorted(ids):
            sm = self.submaps.get(sid)
            if sm is None or sm.gaussians is None or sm.gaussians.offloaded or sm.gaussians.n == 0:
                continue
            if not sm.touches(f_lo, f_hi):
                continue
            view = _BetaView(sm.gaussians, sm.gaussians.rows_in(f_lo, f_hi))
            if view.n == 0:
                continue
            beta = np.zeros(view.n, dtype=np.float64)
            for ev, c in zip(obs.evidences, obs.cleaned):
                free_space_beta(view, ev, cfg, beta=beta, cleaned=c)  # type: ignore[arg-type]
            if not np.any(beta >= cfg.free_min_beta):
                continue
            changed += apply_free_beta(view, beta, cfg)  # type: ignore[arg-type]
            sm.gaussians.update_evidence(view.logodds, view.free_count, view.rows)
            self._forget_decoded(sid)
        return changed

    def _fuse_inactive(self, ids: list[int], own: np.ndarray, obs: Any) -> None:
        """Fuse the evidence falling in inactive submaps the frame only glimpses into those submaps, in place:
        the Gaussians near it are decoded into a scratch store, matched and fused by the core rule, and
        written back with the new ones (re-encoded, x order restored)."""
        cfg = self.cfg
        # Matching looks one hash cell around an evidence point, whose cell may hold a Gaussian a cell away.
        reach = 2.0 * cfg.hash_cell
        for sid in ids:
            sm = self.submaps.get(sid)
            sel = own == sid
            if sm is None or sm.gaussians is None or sm.gaussians.offloaded or not sel.any():
                continue
            part = obs.batch.subset(sel)
            lo, hi = column_minmax(part.mu)
            rows = sm.gaussians.rows_in(lo - reach, hi + reach)
            scratch = GaussianStore.from_arrays(
                sm.gaussians.decode_fields(tuple(FIELDS), rows), cell_size=cfg.hash_cell
            )
            n_old = scratch.n
            fuse_evidence(scratch, part, cfg, stamp=obs.stamp)
            fused = scratch.arrays()
            sm.gaussians = sm.gaussians.replaced(
                rows, {k: v[:n_old] for k, v in fused.items()}, {k: v[n_old:] for k, v in fused.items()}
            )
            sm.num_gaussians = sm.gaussians.n
            if scratch.n > n_old:
                new = scratch.subset(np.arange(n_old, scratch.n))
                b = new.bounds(sigmas=cfg.query_cutoff)
                if b is not None:
                    sm.lo, sm.hi = np.minimum(sm.lo, b[0]), np.maximum(sm.hi, b[1])
                walls = self._wall_ijk(new.mu, new.logodds)
                if len(walls):
                    both = np.concatenate([sm.wall_ijk.astype(np.int64), walls.astype(np.int64)])
                    sm.wall_ijk = unpack_keys(np.unique(pack_keys(both))).astype(np.int32)
            self._forget_decoded(sid)

    def _forget_decoded(self, sid: int) -> None:
        """Drop the decoded copies of submap ``sid`` kept for point queries (its compact arrays changed)."""
        for key in [k for k in self._lru if k[0] == sid]:
            del self._lru[key]

    def _track_camera(self, cam: np.ndarray, stamp_ns: int) -> None:
        sid = int(self.owner(cam[None])[0])
        if sid > 0 and sid in self.submaps:
            prev = self.current
            if prev and prev != sid and prev in self.submaps and self._last_cam is not None:
                self._traversal(prev, sid, self._last_cam, cam)
            self.current = sid
            self.submaps[sid].last_touch = self.frames
        self._last_cam = cam.copy()

    def _traversal(self, a: int, b: int, p: np.ndarray, q: np.ndarray) -> None:
        """Count a camera crossing from submap ``a`` to ``b`` (positions p -> q).

        The straight path is followed (0.1 m steps): a jump between far viewpoints (panoramas 1-2 m apart)
        can cross a third submap, e.g. a room -> the corridor -> the room opposite, so the crossing counts
        on each consecutive pair of submaps along it, not on (a, b). A pair gets a new edge only when the
        path is observed free space.
        """
        n = max(2, int(np.ceil(np.linalg.norm(q - p) / 0.1)) + 1)
        samples = p + np.linspace(0.0, 1.0, n)[:, None] * (q - p)
        own = self.owner(samples)
        own[0], own[-1] = a, b
        seq = [(int(own[0]), 0)]
        for i in range(1, n):
            o = int(own[i])
            if o > 0 and o != seq[-1][0]:
                seq.append((o, i))
        free = None
        for (u, _), (v, i) in itertools.pairwise(seq):
            key = (min(u, v), max(u, v))
            e = self.edges.get(key)
            if e is None:
                if free is None:
                    free = self._with_free(_empty_result(n), samples, None).state.mean() >= 0.8 * STATE_FREE
                if not free or u not in self.submaps or v not in self.submaps:
                    continue
                at = 0.5 * (samples[i - 1] + samples[i])
                e = GraphEdge(key[0], key[1], tuple(float(x) for x in at))  # type: ignore[arg-type]
                self.edges[key] = e
            e.traversals += 1

    # ------------------------------------------------------------------ cache in / out
    def _activate(self, sid: int) -> None:
        sm = self.submaps[sid]
        if sm.gaussians is None:
            return
        if sm.gaussians.n:
            self.cache.append(**sm.gaussians.to_arrays())
        if sm.free is not None and len(sm.free):
            self.free.extend(FreeSpaceCache.from_arrays(sm.free.to_arrays(), voxel=self.free.voxel))
            self._free_lo = np.minimum(self._free_lo, sm.lo - self.free.voxel)
            self._free_hi = np.maximum(self._free_hi, sm.hi + self.free.voxel)
        sm.gaussians = None
        sm.free = None
        sm.wall_ijk = np.zeros((0, 3), np.int32)

    def _deactivate(self, *ids: int) -> None:
        """Move submaps out of the cache (one pass over the cache and the free cache for all of them)."""
        ids = tuple(i for i in ids if i in self.submaps and self.submaps[i].active)
        if not ids:
            return
        own = self.owner(self.cache.mu) if self.cache.n else np.zeros(0, np.int32)
        for sid in ids:
            sub = self.cache.subset(own == sid)
            sm = self.submaps[sid]
            if self.hcfg.compact_on_deactivate and sub.n:
                # Only what changed since the submap's last compaction is visited: a room left and re-entered
                # again and again is not merged over and over (each full pass coarsens it a bit more).
                changed = np.flatnonzero(sub.stamp > sm.compacted_stamp)
                maintain(sub, self._compact_cfg(), visit=changed)
            if sub.n:
                sm.compacted_stamp = max(sm.compacted_stamp, float(sub.stamp.max()))
            self._store_inactive(sm, sub)
            self.events.append(("deactivate", sid, ()))
        self.cache.remove(np.isin(own, ids))
        self._file_free()

    def _file_free(self) -> None:
        """Move the active free voxels owned by inactive submaps into their compact free sets."""
        fa = self.free.arrays()
        if len(fa["keys"]) == 0:
            return
        voxels = unpack_keys(fa["keys"])
        own = self.owner((voxels + 0.5) * self.free.voxel)
        # Owner ids are small integers: a count and a flag table instead of sorting 1e5 voxels (unique, isin).
        present = np.flatnonzero(np.bincount(own))
        ids = [int(i) for i in present if i in self.submaps and not self.submaps[int(i)].active]
        if not ids:
            return
        filed = np.zeros(int(present[-1]) + 1, dtype=bool)
        filed[ids] = True
        out = filed[own]
        for o in ids:
            sm = self.submaps[o]
            sel = own == o
            u, counts, masks = fa["keys"][sel], fa["counts"][sel], fa["masks"][sel]
            if sm.free is not None:
                # Voxels seen while active and before (table keys are unique, the union is not): duplicates
                # merge as FreeSpaceCache.extend does.
                old = sm.free.to_arrays()
                u, inv = np.unique(np.concatenate([u, old["keys"]]), return_inverse=True)
                counts = np.bincount(inv, weights=np.concatenate([counts, old["counts"]]), minlength=len(u))
                merged = np.zeros(len(u), np.int64)
                np.bitwise_or.at(merged, inv, np.concatenate([masks, old["masks"]]))
                counts, masks = counts.astype(np.int64), merged
            sm.free = CompactFree(u, counts, masks, voxel=self.free.voxel)
            ijk = unpack_keys(u)
            i_lo, i_hi = column_minmax(ijk)
            sm.lo = np.minimum(sm.lo, i_lo * self.free.voxel)
            sm.hi = np.maximum(sm.hi, (i_hi + 1) * self.free.voxel)
        keep = ~out
        self.free = FreeSpaceCache.from_arrays({k: v[keep] for k, v in fa.items()}, voxel=self.free.voxel)
        self._reset_free_bounds(voxels[keep])

    def _reset_free_bounds(self, ijk: np.ndarray) -> None:
        """Bounds of the active free cache from its voxel indices (M, 3)."""
        if len(ijk):
            lo, hi = column_minmax(ijk)
            self._free_lo = lo * self.free.voxel
            self._free_hi = (hi + 1) * self.free.voxel
        else:
            self._free_lo, self._free_hi = np.full(3, np.inf), np.full(3, -np.inf)

    def _compact_cfg(self) -> Any:
        k = self.hcfg.compact_merge_scale
        return dataclasses.replace(
            self.cfg, merge_radius=k * self.cfg.merge_radius, merge_mahalanobis=k * self.cfg.merge_mahalanobis
        )

    def _store_inactive(self, sm: Submap, sub: GaussianStore) -> None:
        b = sub.bounds(sigmas=self.cfg.query_cutoff)
        if b is not None:
            sm.lo = np.minimum(sm.lo, b[0])
            sm.hi = np.maximum(sm.hi, b[1])
        sm.gaussians = CompactGaussians.from_store(sub, anchor=sm.anchor_point, float16=self.hcfg.float16)
        sm.num_gaussians = sub.n
        sm.wall_ijk = self._wall_ijk(sub.mu, sub.logodds)

    def _wall_ijk(self, mu: np.ndarray, logodds: np.ndarray) -> np.ndarray:
        sel = logodds > self.hcfg.wall_min_logodds
        if not sel.any():
            return np.zeros((0, 3), np.int32)
        ijk = np.floor(mu[sel].astype(np.float64) / self.free.voxel).astype(np.int64)
        # Unique on packed 1-D keys: far cheaper than np.unique(axis=0).
        return unpack_keys(np.unique(pack_keys(ijk))).astype(np.int32)

    def _enforce_budget(self) -> None:
        budget = self.hcfg.memory_budget_mb * 1e6
        if budget <= 0 or self.memory_bytes() <= budget:
            return
        inactive = sorted(
            (s for s in self.submaps.values() if s.gaussians is not None and not s.gaussians.offloaded),
            key=lambda s: s.last_touch,
        )
        for sm in inactive:
            if self.memory_bytes() <= budget:
                break
            if self.hcfg.budget_policy == "offload":
                sm.gaussians.offload(self._offload_dir() / f"submap_{sm.id}.npz")  # type: ignore[union-attr]
                self.events.append(("offload", sm.id, ()))
            else:
                store = sm.gaussians.to_store(self.cfg.hash_cell)  # type: ignore[union-attr]
                c = self.cfg
                coarse = dataclasses.replace(
                    c,
                    merge_radius=min(2 * c.merge_radius, 0.5 * c.hash_cell),
                    merge_mahalanobis=2 * c.merge_mahalanobis,
                    max_sigma=min(2 * c.max_sigma, c.hash_cell / c.query_cutoff),
                )
                maintain(store, coarse, cursor=0, budget=store.n)
                self._store_inactive(sm, store)
                self.events.append(("coarsen", sm.id, ()))

    def _offload_dir(self) -> Path:
        if self.hcfg.offload_dir:
            return Path(self.hcfg.offload_dir)
        if self._tmpdir is None:
            self._tmpdir = tempfile.TemporaryDirectory(prefix="gem_occ_submaps_")
        return Path(self._tmpdir.name)

    def maintain(self, *, budget: int | None = None) -> tuple[int, int]:
        """One merge / prune pass over the local cache; returns (merged, pruned)."""
        mst = maintain(self.cache, self.cfg, cursor=self._cursor, budget=budget or max(self.cache.n, 1))
        self._cursor = mst.cursor
        return mst.merged, mst.pruned

    # ------------------------------------------------------------------ segmentation
    def resegment(self) -> None:
        """Re-segment the explored space into rooms; carry ids over, split / merge, move Gaussians."""
        self._apply_segmentation(self._segment())

    def _segment(self) -> Segmentation | None:
        """The room segmentation of the current evidence (first half of :meth:`resegment`, changes nothing
        but the count of free voxels new since the last one)."""
        self._new_free = 0
        mc = self.cfg.free_min_count
        fa = self.free.arrays()
        frees = [unpack_keys(fa["keys"][fa["counts"] >= mc])]
        frees += [s.free.ijk(mc) for s in self.submaps.values() if s.free is not None]
        free_ijk = np.concatenate(frees)
        walls = [self._wall_ijk(self.cache.mu, self.cache.logodds)]
        walls += [s.wall_ijk for s in self.submaps.values() if not s.active]
        wall_ijk = np.concatenate([w.astype(np.int64) for w in walls]) if walls else np.zeros((0, 3), np.int64)
        voxel = self.free.voxel
        f = max(1, round(self.hcfg.segment_voxel / voxel))
        if len(free_ijk):
            ext = np.concatenate([free_ijk, wall_ijk]) if len(wall_ijk) else free_ijk
            e_lo, e_hi = column_minmax(ext)
            cells = float(np.prod(e_hi - e_lo + 3)) / f**3
            if cells > self.hcfg.max_grid_voxels:
                # A map too large for the grid is segmented on coarser voxels (bounded time and memory).
                f = int(np.ceil(f * (cells / self.hcfg.max_grid_voxels) ** (1 / 3)))
        return segment_rooms(
            free_ijk, wall_ijk, voxel=voxel * f, door_width=self.hcfg.door_width,
            min_room_area=self.hcfg.min_room_area, min_opening_voxels=self.hcfg.min_opening_voxels,
            free_factor=f,
        )  # fmt: skip

    def _apply_segmentation(self, seg: Segmentation | None) -> None:
        """Second half of :meth:`resegment`: match ids, move Gaussians, update edges and levels."""
        if seg is None:
            return
        ijk, labels = seg.open_voxels()
        keys = pack_keys(ijk)
        label_to_id = self._match_ids(keys, labels, seg)
        seg.owner = seg.owner.astype(np.int16) if len(label_to_id) < 32767 else seg.owner
        seg.open_labels = np.zeros((0, 0, 0), np.int16)  # not needed past this point
        self.seg = seg
        self.seg_ids = label_to_id
        order = np.argsort(keys)
        self.region_keys = keys[order]
        self.region_ids = label_to_id[labels[order]].astype(np.int32)
        self._update_submaps(seg, label_to_id)
        self._reassign()
        self._update_edges(seg, label_to_id)
        self._update_levels()

    def _match_ids(self, keys: np.ndarray, labels: np.ndarray, seg: Segmentation) -> np.ndarray:
        """Submap id of every new segment label: the old submap it overlaps most; merges and splits logged."""
        n_lab = max(seg.segments) if seg.segments else 0
        out = np.zeros(n_lab + 1, dtype=np.int32)
        overlap: dict[tuple[int, int], int] = {}
        if len(self.region_keys):
            pos = np.searchsorted(self.region_keys, keys)
            pos = np.minimum(pos, len(self.region_keys) - 1)
            hit = self.region_keys[pos] == keys
            packed = labels[hit].astype(np.int64) << 32 | self.region_ids[pos[hit]].astype(np.int64)
            if len(packed):
                u, c = np.unique(packed, return_counts=True)
                overlap = {(int(a >> 32), int(a & 0xFFFFFFFF)): int(n) for a, n in zip(u, c)}
        used: set[int] = set()
        for (lab, old), _n in sorted(overlap.items(), key=lambda kv: -kv[1]):
            if out[lab] == 0 and old not in used and old in self.submaps:
                out[lab] = old
                used.add(old)
        for lab in seg.segments:
            if out[lab] == 0:
                out[lab] = self._new_submap(seg.segments[lab])
                split_from = [old for (la, old), _ in overlap.items() if la == lab and old in used]
                if split_from:
                    self.events.append(("split", int(out[lab]), tuple(split_from)))
        # Old submaps that lost their region to another segment were merged into it.
        for (lab, old), _n in sorted(overlap.items(), key=lambda kv: -kv[1]):
            if old not in used and old in self.submaps and out[lab] != old:
                self._merge_submap(old, int(out[lab]))
                used.add(old)
        return out

    def _new_submap(self, info: Any) -> int:
        sid = self._next_id
        self._next_id += 1
        self.submaps[sid] = Submap(
            sid, info.lo.copy(), info.hi.copy(), floor_z=info.floor_z, area=info.area,
            last_touch=self.frames, created=self.frames,
        )  # fmt: skip
        return sid

    def _merge_submap(self, old: int, into: int) -> None:
        """Fold submap ``old`` into ``into``: its Gaussians go to the cache (re-assigned by ownership)."""
        sm = self.submaps[old]
        if not sm.active:
            self._activate(old)
        dst = self.submaps[into]
        dst.lo = np.minimum(dst.lo, sm.lo)
        dst.hi = np.maximum(dst.hi, sm.hi)
        dst.last_touch = max(dst.last_touch, sm.last_touch)
        del self.submaps[old]
        for (a, b), e in list(self.edges.items()):
            if old in (a, b):
                del self.edges[(a, b)]
                other = b if a == old else a
                if other != into:
                    key = (min(other, into), max(other, into))
                    self.edges.setdefault(key, GraphEdge(key[0], key[1], e.doorway)).traversals += e.traversals
        if self.current == old:
            self.current = into
        self.events.append(("merge", into, (old,)))

    def _update_submaps(self, seg: Segmentation, label_to_id: np.ndarray) -> None:
        for lab, info in seg.segments.items():
            sm = self.submaps[int(label_to_id[lab])]
            sm.area = info.area
            sm.floor_z = info.floor_z
            if sm.active:
                sm.lo, sm.hi = info.lo.copy(), info.hi.copy()
            else:
                sm.lo = np.minimum(sm.lo, info.lo)
                sm.hi = np.maximum(sm.hi, info.hi)

    def _reassign(self) -> None:
        """Put every Gaussian where its owner is: cache Gaussians of inactive owners re-activate them,
        inactive submaps' Gaussians owned by another submap move there."""
        if self.cache.n:
            own = self.owner(self.cache.mu)
            inactive = [int(i) for i in np.unique(own) if i in self.submaps and not self.submaps[int(i)].active]
            if inactive:
                out = np.isin(own, inactive)
                arrays = {k: getattr(self.cache, k)[out] for k in FIELDS}
                for o in inactive:
                    self._file_into(self.submaps[o], {k: v[own[out] == o] for k, v in arrays.items()})
                self.cache.remove(out)
        for sid in [i for i, s in self.submaps.items() if not s.active]:
            g = self.submaps[sid].gaussians
            if g is None or g.offloaded or g.n == 0:
                continue
            own = self.owner(g.centres())
            moved = (own != sid) & (own > 0) & np.isin(own, list(self.submaps))
            # A few Gaussians on a boundary that flickers between segmentations stay where they are (queries
            # see both sides anyway); a real change of ownership (split, merge, a grown room) moves them.
            if moved.sum() > max(50, 0.02 * g.n):
                self._move_out(sid, own, moved)
        counts = np.bincount(self.owner(self.cache.mu), minlength=self._next_id) if self.cache.n else None
        for sid, sm in self.submaps.items():
            if sm.active:
                sm.num_gaussians = int(counts[sid]) if counts is not None and sid < len(counts) else 0
            elif sm.gaussians is not None:
                sm.num_gaussians = sm.gaussians.n
        # Empty submaps with no region left disappear.
        alive = {int(v) for v in np.unique(self.region_ids)}
        for sid in [i for i, s in self.submaps.items() if i not in alive and s.num_gaussians == 0]:
            del self.submaps[sid]
            self.edges = {k: e for k, e in self.edges.items() if sid not in k}

    def _move_out(self, sid: int, own: np.ndarray, moved: np.ndarray) -> None:
        """Move the Gaussians of inactive submap ``sid`` whose owner changed to that owner."""
        sm = self.submaps[sid]
        arrays = sm.gaussians.to_arrays()  # type: ignore[union-attr]
        for o in np.unique(own[moved]):
            self._file_into(self.submaps[int(o)], {k: v[own == o] for k, v in arrays.items()})
        keep = GaussianStore.from_arrays({k: v[~moved] for k, v in arrays.items()}, cell_size=self.cfg.hash_cell)
        self._store_inactive(sm, keep)

    def _file_into(self, dst: Submap, part: dict[str, np.ndarray]) -> None:
        """Add Gaussians to submap ``dst`` (the cache when active, else its compact store)."""
        if dst.active:
            self.cache.append(**part)
            return
        if dst.gaussians is not None and dst.gaussians.offloaded:
            dst.gaussians.page_in()
        n_new = len(part["mu"])
        if n_new == 0:
            return
        # Handed over by a moved boundary, the newcomers may cover surfaces the submap saw too (from the other
        # side of the old boundary): merge them with what it holds. Appending them unmerged (encoding only
        # them) cost 0.3 IoU points against flat on the 1-storey perspective building (glimpses fused).
        old = dst.gaussians.to_arrays() if dst.gaussians is not None else None
        arrays = {k: np.concatenate([old[k], part[k]]) for k in FIELDS} if old is not None else part
        store = GaussianStore.from_arrays(arrays, cell_size=self.cfg.hash_cell)
        if self.hcfg.compact_on_deactivate:
            maintain(store, self._compact_cfg(), cursor=store.n - n_new, budget=n_new)
        self._store_inactive(dst, store)

    def _update_edges(self, seg: Segmentation, label_to_id: np.ndarray) -> None:
        seen = set()
        for op in seg.openings:
            a, b = int(label_to_id[op.labels[0]]), int(label_to_id[op.labels[1]])
            if a == b or a not in self.submaps or b not in self.submaps:
                continue
            key = (min(a, b), max(a, b))
            e = self.edges.get(key)
            if e is None:
                e = self.edges[key] = GraphEdge(key[0], key[1], tuple(float(v) for v in op.center))  # type: ignore[arg-type]
            e.doorway = tuple(float(v) for v in op.center)  # type: ignore[assignment]
            e.opening = True
            seen.add(key)
        r = 0.5 * self.hcfg.door_width + seg.voxel
        steps = np.arange(-r, r + 1e-9, seg.voxel)
        around = np.stack(np.meshgrid(steps, steps, steps, indexing="ij"), axis=-1).reshape(-1, 3)
        for key in list(self.edges):
            e = self.edges[key]
            if key not in seen and e.opening:
                e.opening = False
            if not e.opening and e.traversals:
                # A crossing seen under an earlier segmentation (a room not yet cut from its neighbour) must
                # still lie on the boundary of the two submaps; else it was an artifact and the edge goes.
                lab = seg.lookup(np.asarray(e.doorway, float) + around)
                near = set(label_to_id[np.minimum(lab, len(label_to_id) - 1)].tolist())
                if not {key[0], key[1]} <= near:
                    e.traversals = 0
            if not e.opening and e.traversals == 0:
                del self.edges[key]

    def _update_levels(self) -> None:
        zs = sorted(s.floor_z for s in self.submaps.values())
        levels: list[float] = []
        for z in zs:
            if not levels or z - levels[-1] > self.hcfg.level_tolerance:
                levels.append(z)
        for s in self.submaps.values():
            s.floor_level = int(np.argmin([abs(s.floor_z - z) for z in levels])) if levels else 0

    # ------------------------------------------------------------------ graph
    def submap_graph(self) -> BuildingGraph:
        """The building graph: one node per submap, one edge per opening / traversal."""
        nodes = []
        counts = np.bincount(self.owner(self.cache.mu), minlength=self._next_id) if self.cache.n else None
        for sid in sorted(self.submaps):
            sm = self.submaps[sid]
            n = sm.gaussians.n if sm.gaussians is not None else (int(counts[sid]) if counts is not None else 0)
            anchor = np.eye(4)
            anchor[:3, 3] = sm.anchor_point
            nodes.append(
                SubmapNode(
                    id=sid,
                    bounds_min=tuple(float(v) for v in sm.lo),
                    bounds_max=tuple(float(v) for v in sm.hi),  # type: ignore[arg-type]
                    num_gaussians=n,
                    anchor=anchor,
                    floor_level=sm.floor_level,
                    explored_area=sm.area,
                    last_update_ns=sm.last_update_ns,
                    active=sm.active,
                )
            )
        edges = [dataclasses.replace(e) for _, e in sorted(self.edges.items())]
        return BuildingGraph(nodes, edges, self.current)

    def submaps_info(self) -> list[SubmapNode]:
        """Nodes of the graph (what ``MappingPipeline.submaps`` publishes)."""
        return self.submap_graph().nodes

    # ------------------------------------------------------------------ queries
    def _stores_for(self, lo: np.ndarray, hi: np.ndarray, scope: Scope) -> GaussianStore:
        """One store with every Gaussian (of the scope) that can contribute inside [lo, hi]."""
        fields = tuple(FIELDS)
        m = self.hcfg.query_margin
        parts: list[dict[str, np.ndarray]] = []

        q_lo, q_hi = np.asarray(lo, float) - m, np.asarray(hi, float) + m
        in_cache = scope in (None, "building", "local") or (isinstance(scope, int) and self._in_cache(scope))
        if in_cache and self.cache.n:
            inside = in_box(self.cache.mu, q_lo, q_hi)
            if isinstance(scope, int) and not isinstance(scope, bool):
                inside &= self.owner(self.cache.mu) == scope
            if inside.any():
                parts.append({k: getattr(self.cache, k)[inside] for k in fields})
        if scope != "local":
            for sid, sm in self.submaps.items():
                if sm.active or sm.gaussians is None or (isinstance(scope, int) and sid != scope):
                    continue
                if sm.touches(lo, hi, margin=m):
                    part = sm.gaussians.select(q_lo, q_hi, fields)
                    if len(part["mu"]):
                        parts.append(part)
        if not parts:
            return GaussianStore(self.cfg.hash_cell)
        arrays = {k: np.concatenate([p[k] for p in parts]) for k in fields}
        return GaussianStore.from_arrays(arrays, cell_size=self.cfg.hash_cell)

    def _in_cache(self, sid: int) -> bool:
        sm = self.submaps.get(sid)
        return sm is not None and sm.active

    def _check_scope(self, scope: Scope) -> None:
        if scope in (None, "building", "local"):
            return
        if isinstance(scope, bool) or not isinstance(scope, (int, np.integer)) or int(scope) not in self.submaps:
            raise InputError(f"scope: expected 'local', 'building' or a submap id, got {scope!r}")

    def query(self, points: np.ndarray, *, scope: Scope = None) -> QueryResult:
        """State, label, P_occ and label probability at (N, 3) points; visits only submaps near them."""
        self._check_scope(scope)
        pts = check_points(points)
        if len(pts) == 0:
            return query_points(self.cache, self.free, pts, self.cfg)
        if scope in (None, "building"):
            near = [s for s in self.submaps.values() if not s.active and self._any_inside(pts, s)]
            if not near:
                # Only the cache can contribute: query it in place, no copy.
                return query_points(self.cache, self.free, pts, self.cfg)
        if scope in (None, "building"):
            return self._with_free(self._query_accumulated(pts, near), pts, scope)
        store = self._stores_for(*column_minmax(pts), scope)
        return self._with_free(query_points(store, None, pts, self.cfg), pts, scope)

    def _query_accumulated(self, pts: np.ndarray, near: list[Submap]) -> QueryResult:
        """Point query summed store by store (the cache in place, each near inactive submap from a small LRU
        of decoded stores): the same sums as one combined store, without building it per call."""
        pts = np.ascontiguousarray(pts)
        n = len(pts)
        sums = point_sums(n, FIELDS["prob"][0][0])
        m = self.hcfg.query_margin
        for store, lo, hi in [(self.cache, None, None)] + [(self._decoded(sm), sm.lo - m, sm.hi + m) for sm in near]:
            idx = np.arange(n) if lo is None else np.flatnonzero(in_box(pts, lo, hi))
            accumulate_point_sums(store, pts, idx, self.cfg, sums)
        state, label, p_occ, lprob = finish_sums(sums, np.zeros(n, bool), self.cfg.tau_occ)
        return QueryResult(state=state, label=label, p_occ=p_occ, label_prob=lprob)

    def _decoded(self, sm: Submap) -> GaussianStore:
        """Decoded store of an inactive submap, kept in a small LRU (keyed by its compact arrays object)."""
        lru = self._lru
        key = (sm.id, id(sm.gaussians))
        st = lru.pop(key, None)
        if st is None or st[0] is not sm.gaussians:
            st = (sm.gaussians, sm.gaussians.to_store(self.cfg.hash_cell))  # type: ignore[union-attr]
        lru[key] = st
        while sum(v[1].n for v in lru.values()) > _LRU_GAUSSIANS and len(lru) > 1:
            lru.pop(next(iter(lru)))
        return st[1]

    def _with_free(self, r: QueryResult, pts: np.ndarray, scope: Scope) -> QueryResult:
        """Set FREE where the free space of the scope (active cache and inactive submaps near) says so."""
        lo, hi = column_minmax(pts)
        free = np.zeros(len(pts), dtype=bool)
        mc = self.cfg.free_min_count
        if scope in (None, "building", "local") or self._in_cache(int(scope)):  # type: ignore[arg-type]
            free |= self.free.is_free(pts, min_count=mc)
        if scope != "local":
            for sid, sm in self.submaps.items():
                if sm.free is None or (isinstance(scope, int) and sid != scope):
                    continue
                if sm.touches(lo, hi, margin=self.hcfg.query_margin):
                    m = self.hcfg.query_margin
                    near = in_box(pts, sm.lo - m, sm.hi + m)
                    if near.any():
                        free[near] |= sm.free.is_free(pts[near], min_count=mc)
        occ = r.state == STATE_OCCUPIED
        r.state = np.where(occ, STATE_OCCUPIED, np.where(free, STATE_FREE, STATE_UNKNOWN)).astype(np.uint8)
        return r

    def _any_inside(self, pts: np.ndarray, sm: Submap) -> bool:
        m = self.hcfg.query_margin
        if not sm.touches(*column_minmax(pts), margin=m):
            return False
        return bool(np.any(in_box(pts, sm.lo - m, sm.hi + m)))

    def iter_box(
        self, bbox_min: np.ndarray, bbox_max: np.ndarray, resolution: float, *, scope: Scope = None
    ) -> Iterator[tuple[np.ndarray, tuple[int, int, int], QueryResult]]:
        """Stream a dense box submap by submap: (first cell index (3,), chunk shape, result) per chunk.

        The box is cut into disjoint tiles; tiles meeting no submap's bounds (nor the local window) are
        skipped, the others trimmed to the submaps they meet, so cells outside every submap are never
        evaluated (they are UNKNOWN) and no global tensor is built. A chunk's cells are exact: every
        Gaussian and free voxel that reaches them, from whichever submap, takes part — the cache's rows in
        place, inactive submaps from their compact arrays (``CompactGaussians.splat_box``), free space
        rasterized from the active table and the submaps' sorted voxels.
        """
        self._check_scope(scope)
        shape = box_shape(bbox_min, bbox_max, resolution)
        bmin = np.asarray(bbox_min, dtype=np.float64).reshape(3)
        res = float(resolution)
        m = self.hcfg.query_margin
        local = scope in (None, "building", "local") or self._in_cache(int(scope))  # type: ignore[arg-type]
        inactive = [
            sm
            for sid, sm in sorted(self.submaps.items())
            if scope != "local" and (not isinstance(scope, int) or isinstance(scope, bool) or sid == scope)
        ]
        n_classes = FIELDS["prob"][0][0]
        reach = max(m, centre_reach(self.cfg))  # of cache rows, selected by centre
        for a, b in self._tiles(bmin, shape, res, self._chunks(scope)):
            c_lo = bmin + a * res
            c_hi = bmin + b * res
            cshape = tuple(int(v) for v in b - a)
            rows = self._cache_rows(c_lo - reach, c_hi + reach, scope) if local else None
            subs = [sm for sm in inactive if sm.gaussians is not None and sm.touches(c_lo, c_hi, margin=m)]
            frees = [sm.free for sm in inactive if sm.free is not None and sm.touches(c_lo, c_hi, margin=m)]
            with_active_free = local and len(self.free) and _meets(self._free_lo, self._free_hi, c_lo, c_hi)

            def splat(
                lo: np.ndarray, fshape: tuple[int, int, int], fres: float, sums: tuple, rows=rows, subs=subs
            ) -> None:
                if rows is not None and len(rows):
                    accumulate_box_sums(self.cache, lo, fshape, fres, self.cfg, sums, idx=rows)
                for sm in subs:
                    sm.gaussians.splat_box(lo, fshape, fres, self.cfg, sums)  # type: ignore[union-attr]

            def free_cells(
                lo: np.ndarray, fshape: tuple[int, int, int], fres: float, frees=frees, active=with_active_free
            ) -> np.ndarray:
                out = np.zeros(int(np.prod(fshape)), dtype=bool)
                mc = self.cfg.free_min_count
                if active:
                    self.free.rasterize(lo, fshape, fres, min_count=mc, out=out)
                for f in frees:
                    f.rasterize(lo, fshape, fres, min_count=mc, out=out)
                return out

            r = query_box_with(splat, free_cells, c_lo, cshape, res, self.cfg, n_classes=n_classes)  # type: ignore[arg-type]
            yield a, cshape, r  # type: ignore[misc]

    def _cache_rows(self, lo: np.ndarray, hi: np.ndarray, scope: Scope) -> np.ndarray:
        """Rows of the cache whose centre lies in [lo, hi] (and, for a submap scope, owned by it)."""
        if self.cache.n == 0:
            return np.zeros(0, np.int64)
        inside = in_box(self.cache.mu, lo, hi)
        if isinstance(scope, int) and not isinstance(scope, bool):
            rows = np.flatnonzero(inside)
            return rows[self.owner(self.cache.mu[rows]) == scope]
        return np.flatnonzero(inside)

    def _tiles(
        self, bmin: np.ndarray, shape: tuple[int, int, int], res: float, chunks: list[tuple[np.ndarray, np.ndarray]]
    ) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """Disjoint tiles of the box grid (cell index ranges [a, b)) cut to the chunks they meet.

        Tiles of at most ``_TILE`` cells a side are evaluated once each; a tile meeting no chunk (no submap,
        no cache) is skipped, and a tile is trimmed to the bounding box of the chunks it meets.
        """
        if not chunks:
            return
        c_lo = np.array([c[0] for c in chunks])
        c_hi = np.array([c[1] for c in chunks])
        n = np.asarray(shape)
        for ti in range(0, n[0], _TILE):
            for tj in range(0, n[1], _TILE):
                for tk in range(0, n[2], _TILE):
                    a = np.array([ti, tj, tk])
                    b = np.minimum(a + _TILE, n)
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

    def _chunks(self, scope: Scope) -> list[tuple[np.ndarray, np.ndarray]]:
        """Boxes to evaluate, padded: the local window (cache Gaussians and active free space, all that
        active submaps hold) and each inactive submap's bounds (its Gaussians and free voxels)."""
        m = self.hcfg.query_margin
        out = []
        if scope in (None, "building", "local") or self._in_cache(int(scope)):  # type: ignore[arg-type]
            lo, hi = self._free_lo.copy(), self._free_hi.copy()
            if self.cache.n:
                c_lo, c_hi = column_minmax(self.cache.mu)
                lo, hi = np.minimum(lo, c_lo), np.maximum(hi, c_hi)
            if np.all(hi >= lo):
                if isinstance(scope, int) and not isinstance(scope, bool):
                    sm = self.submaps[int(scope)]
                    own = self.owner(self.cache.mu) == scope if self.cache.n else np.zeros(0, bool)
                    s_lo, s_hi = sm.lo.copy(), sm.hi.copy()
                    if own.any():
                        mu = self.cache.mu[own].astype(np.float64)
                        s_lo, s_hi = np.minimum(s_lo, mu.min(axis=0)), np.maximum(s_hi, mu.max(axis=0))
                    lo, hi = np.maximum(lo, s_lo), np.minimum(hi, s_hi)
                out.append((lo - m, hi + m))
        if scope != "local":
            for sid, sm in sorted(self.submaps.items()):
                if sm.active or (isinstance(scope, int) and not isinstance(scope, bool) and sid != scope):
                    continue
                out.append((np.asarray(sm.lo, float) - m, np.asarray(sm.hi, float) + m))
        return out

    def query_box(
        self, bbox_min: np.ndarray, bbox_max: np.ndarray, resolution: float, *, scope: Scope = None
    ) -> tuple[tuple[int, int, int], QueryResult]:
        """Dense query with the contract's layout (flat index (i*ny + j)*nz + k), assembled from chunks."""
        shape = box_shape(bbox_min, bbox_max, resolution)
        nx, ny, nz = shape
        out = _empty_result(nx * ny * nz)
        grids = [a.reshape(shape) for a in (out.state, out.label, out.p_occ, out.label_prob)]
        for a, cshape, r in self.iter_box(bbox_min, bbox_max, resolution, scope=scope):
            sl = tuple(slice(int(a[d]), int(a[d]) + cshape[d]) for d in range(3))
            for g, v in zip(grids, (r.state, r.label, r.p_occ, r.label_prob)):
                g[sl] = v.reshape(cshape)
        return shape, out

    # ------------------------------------------------------------------ persistence
    def state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """(header, arrays) for the map file: cache, compact submaps, free cache, graph, segmentation."""
        arrays: dict[str, np.ndarray] = {f"hier_c_{k}": v for k, v in self.cache.arrays().items()}
        arrays.update({f"hier_f_{k}": v for k, v in self.free.arrays().items()})
        subs = []
        for sid, sm in sorted(self.submaps.items()):
            d = {
                "id": sid, "lo": sm.lo.tolist(), "hi": sm.hi.tolist(), "floor_z": sm.floor_z, "area": sm.area,
                "last_touch": sm.last_touch, "last_update_ns": sm.last_update_ns, "floor_level": sm.floor_level,
                "created": sm.created, "num_gaussians": sm.num_gaussians, "active": sm.active,
                # None until compacted: the header is plain JSON (no -Infinity).
                "compacted_stamp": sm.compacted_stamp if np.isfinite(sm.compacted_stamp) else None,
            }  # fmt: skip
            if sm.gaussians is not None:
                d["float16"] = sm.gaussians.float16
                d["anchor"] = sm.gaussians.anchor.tolist()
                for k, v in sm.gaussians.arrays().items():
                    arrays[f"hier_s{sid}_{k}"] = v
                arrays[f"hier_s{sid}_wall"] = sm.wall_ijk
            if sm.free is not None:
                for k, v in sm.free.to_arrays().items():
                    arrays[f"hier_sf{sid}_{k}"] = v
            subs.append(d)
        arrays["hier_region_keys"] = self.region_keys
        arrays["hier_region_ids"] = self.region_ids
        arrays["hier_seg_ids"] = self.seg_ids
        if self.seg is not None:
            arrays["hier_owner"] = self.seg.owner
            arrays["hier_owner_origin"] = np.asarray(self.seg.origin, np.int64)
        header = {
            "submaps": subs,
            "graph": self.submap_graph().to_dict(),
            "edges": [e.to_dict() for _, e in sorted(self.edges.items())],
            "seg_voxel": self.seg.voxel if self.seg is not None else self.free.voxel,
            "frames": self.frames, "current": self.current, "cursor": self._cursor, "next_id": self._next_id,
        }  # fmt: skip
        return header, arrays

    @classmethod
    def from_flat(cls, config: Any, store: GaussianStore, free: FreeSpaceCache) -> HierarchicalMemory:
        """A hierarchy built from a flat map (its Gaussians and free space), segmented into rooms now."""
        mem = cls(config)
        mem.cache = store.copy()
        fa = free.arrays()
        mem.free = FreeSpaceCache.from_arrays(fa, voxel=mem.cfg.free_voxel)
        mem._reset_free_bounds(unpack_keys(fa["keys"]))
        mem.resegment()
        return mem

    @classmethod
    def from_state(cls, config: Any, header: dict[str, Any], arrays: dict[str, np.ndarray]) -> HierarchicalMemory:
        """Inverse of :meth:`state`; MapFormatError when parts are missing."""
        mem = cls(config)
        try:
            mem.cache = GaussianStore.from_arrays(
                {k: arrays[f"hier_c_{k}"] for k in FIELDS}, cell_size=mem.cfg.hash_cell
            )
            mem.free = FreeSpaceCache.from_arrays(
                {k: arrays[f"hier_f_{k}"] for k in ("keys", "counts", "masks")}, voxel=mem.cfg.free_voxel
            )
            mem._reset_free_bounds(unpack_keys(arrays["hier_f_keys"]))
            for d in header["submaps"]:
                sid = int(d["id"])
                sm = Submap(
                    sid, np.asarray(d["lo"], float), np.asarray(d["hi"], float), floor_z=float(d["floor_z"]),
                    area=float(d["area"]), last_touch=int(d["last_touch"]), last_update_ns=int(d["last_update_ns"]),
                    floor_level=int(d["floor_level"]), created=int(d["created"]), num_gaussians=int(d["num_gaussians"]),
                    compacted_stamp=-np.inf if d.get("compacted_stamp") is None else float(d["compacted_stamp"]),
                )  # fmt: skip
                if not d["active"]:
                    g = {k: arrays[f"hier_s{sid}_{k}"] for k in FIELDS}
                    sm.gaussians = CompactGaussians(g, anchor=np.asarray(d["anchor"]), float16=bool(d["float16"]))
                    sm.wall_ijk = arrays[f"hier_s{sid}_wall"]
                if f"hier_sf{sid}_keys" in arrays:
                    sm.free = CompactFree(
                        arrays[f"hier_sf{sid}_keys"],
                        arrays[f"hier_sf{sid}_counts"],
                        arrays[f"hier_sf{sid}_masks"],
                        voxel=mem.cfg.free_voxel,
                    )
                mem.submaps[sid] = sm
            mem.edges = {}
            for e in header["edges"]:
                ge = GraphEdge.from_dict(e)
                mem.edges[(ge.from_id, ge.to_id)] = ge
            mem.region_keys = np.asarray(arrays["hier_region_keys"], np.int64)
            mem.region_ids = np.asarray(arrays["hier_region_ids"], np.int32)
            mem.seg_ids = np.asarray(arrays["hier_seg_ids"], np.int32)
            if "hier_owner" in arrays:
                owner = arrays["hier_owner"]
                mem.seg = Segmentation(
                    origin=np.asarray(arrays["hier_owner_origin"], np.int64),
                    voxel=float(header["seg_voxel"]),
                    owner=owner,
                    open_labels=np.zeros((0, 0, 0), np.int16),
                )
            mem.frames = int(header["frames"])
            mem.current = int(header["current"])
            mem._cursor = int(header["cursor"])
            mem._next_id = int(header["next_id"])
        except (KeyError, TypeError, ValueError) as exc:
            raise MapFormatError(f"hierarchy state is incomplete or malformed: {exc}") from exc
        return mem


class _BetaView:
    """What ``core.freespace`` reads and updates of a store, decoded from an inactive submap's arrays."""

    def __init__(self, g: CompactGaussians, rows: np.ndarray) -> None:
        a = g.decode_fields(("mu", "cov", "logodds", "free_count"), rows)
        self.mu, self.cov = a["mu"], a["cov"]
        self.logodds, self.free_count = a["logodds"], a["free_count"]
        self.rows = rows
        self.n = len(rows)


_CARVE_MARGIN = 0.5
"""m around a frame's cameras and hits within which a glimpsed submap's Gaussians are tested for free space."""


_LRU_GAUSSIANS = 400_000
"""Decoded Gaussians kept for point queries of inactive submaps (~47 MB at most; not in memory_bytes)."""


_TILE = 128
"""Cells per side of a dense-query tile (at most 2M cells evaluated at once)."""


def _meets(a_lo: np.ndarray, a_hi: np.ndarray, b_lo: np.ndarray, b_hi: np.ndarray) -> bool:
    return bool(np.all(a_lo <= b_hi) and np.all(a_hi >= b_lo))


def _lap(t0: float) -> float:
    return (time.perf_counter() - t0) * 1e3
