"""One room-level submap: its Gaussians at rest (when inactive), bounds and bookkeeping."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gem_occ_ros.hierarchy.compact import CompactFree, CompactGaussians
from gem_occ_ros.hierarchy.summary import LodSummary

__all__ = ["Submap", "floor_centre"]


@dataclass
class Submap:
    """A submap of the hierarchical memory.

    While active its Gaussians live in the local cache (``gaussians`` is None); while inactive they are
    held compactly in ``gaussians`` (in RAM or offloaded to disk).

    Attributes:
        id: Stable id.
        lo: (3,) minimum corner of its free space and Gaussians (m).
        hi: (3,) maximum corner.
        floor_z: Floor height (m) of its free space.
        area: Floor footprint (m^2) of its observed free space.
        gaussians: Compact Gaussians when inactive, None when in the cache.
        free: Its free-space voxels when inactive (None while they are in the active free cache).
        wall_ijk: (W, 3) segmentation voxels with its wall evidence, kept while inactive.
        num_gaussians: Gaussians it holds (updated on (de)activation and re-segmentation).
        last_touch: Observation index of the last evidence in it.
        last_update_ns: Stamp (ns) of that evidence.
        floor_level: Storey index.
        created: Observation index it was created at.
        compacted_stamp: Latest Gaussian stamp at its last compaction (Gaussians updated later are new to it).
        linger: Observations without evidence before it leaves the cache (0 = ``hierarchy.deactivate_after``;
            grown by the paging hysteresis, ``paging.note_visit``).
        left_at: Observation index it last left the cache at (-1 = never).
        lod: Its level-of-detail summary while inactive (None while active or until built; stale while
            ``lod_token``: ``hierarchy.lod``).
        lod_dirty: (2, 3) box (m) where ``lod`` is stale (None: all of it, when ``lod_token``).
        lod_token: Token of its content since the summary went stale (0: the summary is current).
    """

    id: int
    lo: np.ndarray
    hi: np.ndarray
    floor_z: float = 0.0
    area: float = 0.0
    gaussians: CompactGaussians | None = None
    free: CompactFree | None = None
    wall_ijk: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.int64))
    num_gaussians: int = 0
    last_touch: int = 0
    last_update_ns: int = 0
    floor_level: int = 0
    created: int = 0
    compacted_stamp: float = -np.inf
    linger: int = 0
    left_at: int = -1
    lod: LodSummary | None = None
    lod_dirty: np.ndarray | None = None
    lod_token: int = 0

    @property
    def active(self) -> bool:
        return self.gaussians is None

    @property
    def anchor_point(self) -> np.ndarray:
        """Centre of the submap's floor (origin of its compact centres and of its anchor pose)."""
        return floor_centre(self.lo, self.hi, self.floor_z)

    def touches(self, lo: np.ndarray, hi: np.ndarray, *, margin: float = 0.0) -> bool:
        """Whether the box [lo, hi] meets the submap's bounds grown by ``margin``."""
        return bool(np.all(np.asarray(lo) <= self.hi + margin) and np.all(np.asarray(hi) >= self.lo - margin))

    def memory_bytes(self) -> int:
        """RAM held by its compact Gaussians, free voxels, wall voxels and level-of-detail summary."""
        g = self.gaussians.memory_bytes() if self.gaussians is not None else 0
        f = self.free.memory_bytes() if self.free is not None else 0
        lod = self.lod.memory_bytes() if self.lod is not None else 0
        return int(g + f + self.wall_ijk.nbytes + lod)


def floor_centre(lo: np.ndarray, hi: np.ndarray, floor_z: float) -> np.ndarray:
    """(3,) centre of the box [lo, hi] (m) on the floor at height ``floor_z``: ``Submap.anchor_point``."""
    c = 0.5 * (np.asarray(lo, float) + np.asarray(hi, float))
    c[2] = floor_z
    return c
