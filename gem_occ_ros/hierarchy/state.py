"""The state every part of the hierarchical memory shares: the local cache, the submaps, the segmentation.

Where the Gaussians are:

- the **local cache** is one GaussianStore holding the Gaussians of the active submaps (those the current
  evidence touches) and Gaussians not yet assigned to a room; fusion, free-space updates and maintenance
  run on it only;
- an **inactive submap** holds its Gaussians compactly (``CompactGaussians``), compacted by merge / prune
  when it left the cache, possibly offloaded to disk under a memory budget.

Every Gaussian is in exactly one place. Which submap owns a point is decided by the latest room
segmentation of the map (:meth:`HierarchyState.owner`). Free space is partitioned the same way: the active
free cache (a ``FreeSpaceCache``) covers the local window, an inactive submap keeps its free voxels as sorted
compact arrays (``CompactFree``).

The job modules (``integration``, ``paging``, ``resegment``, ``topology``, ``queries``, ``persistence``) are
functions of a :class:`HierarchyState`; this module imports none of them.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, field

import numpy as np

from gem_occ_ros.core.arrays import column_minmax
from gem_occ_ros.core.config import CoreConfig
from gem_occ_ros.core.freespace import FreeSpaceCache
from gem_occ_ros.core.spatial_hash import key_bounds, pack_keys, unpack_keys
from gem_occ_ros.core.store import GaussianStore
from gem_occ_ros.hierarchy.compact import CompactGaussians
from gem_occ_ros.hierarchy.config import HierarchyConfig
from gem_occ_ros.hierarchy.deferred import Leaving, PendingSegmentation
from gem_occ_ros.hierarchy.graph import GraphEdge
from gem_occ_ros.hierarchy.seg_grid import wall_voxels
from gem_occ_ros.hierarchy.segmentation import Segmentation
from gem_occ_ros.hierarchy.submap import Submap
from gem_occ_ros.hierarchy.summary import LodShelf

__all__ = ["Event", "HierarchyState", "OwnerChanges", "wall_set"]

Event = tuple[str, int, tuple[int, ...]]
"""(kind, submap id, other submap ids): ``deactivate``, ``offload``, ``coarsen``, ``split``, ``merge``."""


def wall_set(mu: np.ndarray, logodds: np.ndarray, threshold: float, voxel: float) -> np.ndarray:
    """Distinct int32 indices (W, 3) of the voxels of edge ``voxel`` holding a centre whose log-odds exceed
    ``threshold`` (``HierarchyState.wall_ijk``)."""
    sel = logodds > threshold
    if not sel.any():
        return np.zeros((0, 3), np.int32)
    ijk = np.floor(mu[sel].astype(np.float64) / voxel).astype(np.int64)
    # Unique on packed 1-D keys: far cheaper than np.unique(axis=0).
    return unpack_keys(np.unique(pack_keys(ijk))).astype(np.int32)


class OwnerChanges:
    """Where the owning submap of the segmentation grid changed between two segmentations (on the new
    grid's voxels, which cover the old grid's: ``owner_changes``)."""

    def __init__(self, seg: Segmentation, diff: np.ndarray) -> None:
        self.seg = seg
        self.diff = diff

    def meets(self, lo: np.ndarray, hi: np.ndarray) -> bool:
        """Whether a point in the box [lo, hi] (m) may have another owner than before."""
        inv = 1.0 / self.seg.voxel
        a = np.floor(np.asarray(lo, np.float64) * inv).astype(np.int64) - self.seg.origin - 1
        b = np.floor(np.asarray(hi, np.float64) * inv).astype(np.int64) - self.seg.origin + 2
        # Outside the new grid (which covers the old one) a point has no owner in either.
        a, b = np.maximum(a, 0), np.minimum(b, self.diff.shape)
        if np.any(b <= a):
            return False
        return bool(self.diff[a[0] : b[0], a[1] : b[1], a[2] : b[2]].any())


@dataclass
class HierarchyState:
    """Everything the hierarchical memory holds; the job modules read and update it in place.

    Attributes:
        cfg: The core section (``mapper``) of the configuration.
        hcfg: The ``hierarchy`` section.
        cache: The local cache (Gaussians of the active submaps and of no submap yet).
        free: The active free cache.
        submaps: Submaps by id.
        edges: Graph edges by (smaller id, larger id).
        seg: The latest applied segmentation (None before the first).
        pending: A re-segmentation taken on a period observation, applied on a later one (``hierarchy.deferred``).
        decoded: Decoded stores of inactive submaps kept for point queries, by (submap id, id of its arrays).
        seg_ids: Segmentation label -> submap id (0 = none).
        region_keys: Sorted packed keys of the open voxels of the latest segmentation.
        region_ids: Submap id of each of those voxels.
        frames: Observations integrated.
        new_free: Free voxels the cache gained since the last segmentation.
        current: Submap of the camera (0 = none).
        cursor: Maintenance cursor over the cache.
        next_id: Id the next new submap gets.
        last_cam: Camera position of the previous observation.
        free_lo: (3,) lower bound of what the active free cache may hold (m).
        free_hi: (3,) upper bound.
        events: What happened to submaps, in order (for diagnostics and tests).
        offload_tmp: Temporary folder for offloaded submaps when ``hierarchy.offload_dir`` is empty.
        lod_ms: Wall time (ms) spent refreshing level-of-detail summaries so far.
        lod_shelf: Summaries computed by this memory or its copies (shared with them).
        reassign_due: An applied segmentation's re-assignment of Gaussians is still to run
            (``resegment.finish_reassign``).
        owner_changed: Where that segmentation changed ownership (None: unknown, check every submap).
        maintain_due: Observation count since which a maintenance of the cache is due (-1: none).
        leave_next: Submaps that leave the cache at the start of the next observation.
        leaving: Submaps out of the cache whose compaction is under way (``paging.start_leaving``).
        unfiled: Free voxels of submaps that left the cache may still be in the active free cache (filed on
            a later observation, ``paging.file_free``).
        recheck: Inactive submaps whose Gaussians changed since the last re-segmentation checked them
            (stored, filed into, fused, coarsened, or offloaded through one): the next checks their owners
            in full (``resegment.reassign``).
    """

    cfg: CoreConfig
    hcfg: HierarchyConfig
    cache: GaussianStore
    free: FreeSpaceCache
    submaps: dict[int, Submap] = field(default_factory=dict)
    edges: dict[tuple[int, int], GraphEdge] = field(default_factory=dict)
    seg: Segmentation | None = None
    pending: PendingSegmentation | None = None
    decoded: dict[tuple[int, int], tuple[CompactGaussians, GaussianStore]] = field(default_factory=dict)
    seg_ids: np.ndarray = field(default_factory=lambda: np.zeros(1, dtype=np.int32))
    region_keys: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    region_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int32))
    frames: int = 0
    new_free: int = 0
    current: int = 0
    cursor: int = 0
    next_id: int = 1
    last_cam: np.ndarray | None = None
    free_lo: np.ndarray = field(default_factory=lambda: np.full(3, np.inf))
    free_hi: np.ndarray = field(default_factory=lambda: np.full(3, -np.inf))
    events: list[Event] = field(default_factory=list)
    offload_tmp: tempfile.TemporaryDirectory[str] | None = None
    lod_ms: float = 0.0
    lod_shelf: LodShelf = field(default_factory=LodShelf)
    recheck: set[int] = field(default_factory=set)
    unfiled: bool = False
    reassign_due: bool = False
    owner_changed: OwnerChanges | None = None
    maintain_due: int = -1
    leave_next: tuple[int, ...] = ()
    leaving: Leaving | None = None

    @classmethod
    def empty(cls, cfg: CoreConfig, hcfg: HierarchyConfig) -> HierarchyState:
        """An empty map with these configuration sections."""
        return cls(cfg, hcfg, GaussianStore(cfg.hash_cell), FreeSpaceCache(cfg.free_voxel))

    @property
    def num_gaussians(self) -> int:
        """Gaussians in the cache and in every inactive submap."""
        return self.cache.n + sum(s.gaussians.n for s in self.submaps.values() if s.gaussians is not None)

    @property
    def active_ids(self) -> list[int]:
        """Ids of the submaps in the cache, sorted."""
        return sorted(i for i, s in self.submaps.items() if s.active)

    def memory_bytes(self) -> int:
        """Resident bytes: cache store, compact submaps, free cache and the segmentation bookkeeping."""
        b = self.cache.memory_bytes() + self.free.memory_bytes()
        b += sum(s.memory_bytes() for s in self.submaps.values())
        b += self.region_keys.nbytes + self.region_ids.nbytes
        if self.seg is not None:
            b += self.seg.owner.nbytes
        return int(b)

    def owner(self, points: np.ndarray) -> np.ndarray:
        """Submap id owning each (N, 3) point by the latest segmentation (0 = none yet)."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if self.seg is None or len(pts) == 0:
            return np.zeros(len(pts), dtype=np.int32)
        lab = self.seg.lookup(pts)
        return self.seg_ids[np.minimum(lab, len(self.seg_ids) - 1)]

    def owner_of_keys(self, keys: np.ndarray) -> np.ndarray:
        """:meth:`owner` of the centres of the free-cache voxels with packed ``keys``."""
        if self.seg is None or len(keys) == 0:
            return np.zeros(len(keys), dtype=np.int32)
        lab = self.seg.lookup_keys(keys, self.free.voxel)
        return self.seg_ids[np.minimum(lab, len(self.seg_ids) - 1)]

    def wall_ijk(self, mu: np.ndarray, logodds: np.ndarray, *, unique: bool = True) -> np.ndarray:
        """Free-voxel indices (W, 3) of the Gaussians that are wall evidence for the segmentation (with
        ``unique`` False, one row per such Gaussian, int64)."""
        if not unique:
            return wall_voxels(mu, logodds, self.hcfg.wall_min_logodds, self.free.voxel)
        return wall_set(mu, logodds, self.hcfg.wall_min_logodds, self.free.voxel)

    def reset_free_bounds(self, ijk: np.ndarray) -> None:
        """Bounds of the active free cache from its voxel indices (M, 3), or their packed keys (M,)."""
        if len(ijk):
            lo, hi = key_bounds(ijk) if ijk.ndim == 1 else column_minmax(ijk)
            self.free_lo = lo * self.free.voxel
            self.free_hi = (hi + 1) * self.free.voxel
        else:
            self.free_lo, self.free_hi = np.full(3, np.inf), np.full(3, -np.inf)

    def forget_decoded(self, sid: int) -> None:
        """Drop the decoded copies of submap ``sid`` kept for point queries (its compact arrays changed)."""
        for key in [k for k in self.decoded if k[0] == sid]:
            del self.decoded[key]
