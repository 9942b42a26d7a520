"""FlatMemory: the GEM-Occ memory M = (G_occ, R_free) as one Gaussian store and one free-space cache.

Per observation (a single frame or a pano-centric group fused as one observation): evidence Gaussians ->
free-space evidence on the memory as it was (projective beta, max over the group's sub-cameras) -> match +
fuse + insert, while a second thread carves the free cache from the cleaned depth -> merge / prune every
``maintenance_period`` observations, ``maintenance_budget`` Gaussians at a time.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from gem_occ_ros.core.config import CoreConfig
from gem_occ_ros.core.freespace import FreeSpaceCache
from gem_occ_ros.core.maintenance import maintain
from gem_occ_ros.core.query import query_box, query_points
from gem_occ_ros.core.steps import IntegrateStats, integrate_observation
from gem_occ_ros.core.store import FIELDS, GaussianStore
from gem_occ_ros.types import LocalEvidence, QueryResult

__all__ = ["FREE_ARRAYS", "HASH_ARRAYS", "FlatMemory"]

HASH_ARRAYS = ("cell_of", "next", "keys", "heads")
"""The spatial hash's arrays in a saved flat map (``h_<name>``)."""
FREE_ARRAYS = ("keys", "counts", "masks")
"""The free-space cache's arrays in a saved map (``f_<name>``)."""


class FlatMemory:
    """One Gaussian store with its spatial hash and one free-space cache.

    Args:
        cfg: The core's parameters.
    """

    kind = "flat"

    def __init__(self, cfg: CoreConfig) -> None:
        self.cfg = cfg
        self.store = GaussianStore(cfg.hash_cell)
        self.free = FreeSpaceCache(cfg.free_voxel)
        self._frames = 0
        self._cursor = 0

    @property
    def frames(self) -> int:
        """Observations integrated so far."""
        return self._frames

    @property
    def num_gaussians(self) -> int:
        """Gaussians in the store."""
        return self.store.n

    def integrate(self, evidences: Sequence[LocalEvidence]) -> IntegrateStats:
        """Fuse one observation (all sub-cameras of a group together)."""
        cfg = self.cfg
        st = IntegrateStats()
        integrate_observation(self.store, self.free, list(evidences), cfg, st)

        self._frames += 1
        t = time.perf_counter()
        if cfg.maintenance_period and self._frames % cfg.maintenance_period == 0:
            mst = maintain(self.store, cfg, cursor=self._cursor)
            self._cursor, st.merged, st.pruned = mst.cursor, mst.merged, mst.pruned
        st.ms["maintenance"] = (time.perf_counter() - t) * 1e3
        st.ms["total"] = sum(st.ms.values())
        st.num_gaussians = self.store.n
        return st

    def maintain(self, *, budget: int | None = None) -> tuple[int, int]:
        """One merge / prune pass over ``budget`` Gaussians (None: all); (merged, pruned)."""
        mst = maintain(self.store, self.cfg, cursor=self._cursor, budget=budget or max(self.store.n, 1))
        self._cursor = mst.cursor
        return mst.merged, mst.pruned

    def query(self, points: np.ndarray) -> QueryResult:
        """State, label, P_occ and label probability at (N, 3) map-frame points."""
        return query_points(self.store, self.free, points, self.cfg)

    def query_box(
        self, bbox_min: np.ndarray, bbox_max: np.ndarray, resolution: float, *, exact: bool = False
    ) -> tuple[tuple[int, int, int], QueryResult]:
        """Dense query of the box on a grid of ``resolution`` (always exact: the flat memory has no coarser level)."""
        return query_box(self.store, self.free, bbox_min, bbox_max, resolution, self.cfg)

    def bounds(self, *, sigmas: float = 1.0) -> tuple[np.ndarray, np.ndarray] | None:
        """(min, max) corners of the Gaussians widened by ``sigmas`` std-devs; None while empty."""
        return self.store.bounds(sigmas=sigmas)

    def centres_in_box(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """(N, 3) float64 centres of the Gaussians inside [lo, hi)."""
        mu = self.store.mu.astype(np.float64)
        return mu[np.all((mu >= lo) & (mu < hi), axis=1)]

    def memory_bytes(self) -> int:
        """Bytes of the store (with its hash) and the free-space cache."""
        return self.store.memory_bytes() + self.free.memory_bytes()

    def stats(self) -> dict[str, Any]:
        """Free voxels and bytes per Gaussian."""
        return {"free_voxels": len(self.free), "bytes_per_gaussian": self.store.bytes_per_gaussian()}

    def reset(self) -> None:
        """Forget the whole map."""
        self.store.clear()
        self.free.clear()
        self._frames = 0
        self._cursor = 0

    def read_copy(self) -> FlatMemory:
        """A deep copy sharing the configuration section."""
        return copy.deepcopy(self, {id(self.cfg): self.cfg})

    def submap_graph(self) -> None:
        """A flat memory has no submaps."""
        return None

    def flat_arrays(self) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """The store's fields and the free cache's arrays."""
        return self.store.arrays(), self.free.arrays()

    def state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """Counters, the store's fields, its hash as it is (neighbour order kept) and the free cache."""
        arrays = {f"g_{k}": v for k, v in self.store.arrays().items()}
        arrays.update({f"h_{k}": v for k, v in self.store.hash_state().items()})
        arrays.update({f"f_{k}": v for k, v in self.free.arrays().items()})
        header = {
            "counts": {"gaussians": self.store.n, "free_voxels": len(self.free)},
            "frames": self._frames,
            "cursor": self._cursor,
        }
        return header, arrays

    @classmethod
    def from_state(cls, cfg: CoreConfig, header: dict[str, Any], arrays: dict[str, np.ndarray]) -> FlatMemory:
        """The memory ``state()`` wrote; ValueError naming what is missing or malformed."""
        n = int(header.get("counts", {}).get("gaussians", -1))
        names = [f"g_{k}" for k in FIELDS] + [f"h_{k}" for k in HASH_ARRAYS] + [f"f_{k}" for k in FREE_ARRAYS]
        missing = [k for k in names if k not in arrays]
        if missing:
            raise ValueError(f"missing arrays {missing}")
        for k, (shape, dt) in FIELDS.items():
            a = arrays[f"g_{k}"]
            if a.shape != (n, *shape) or a.dtype != np.dtype(dt):
                raise ValueError(f"array g_{k} has shape {a.shape} {a.dtype}, expected {(n, *shape)} {dt}")
        mem = cls(cfg)
        mem.store = GaussianStore.from_state(
            {k: arrays[f"g_{k}"] for k in FIELDS},
            {k: arrays[f"h_{k}"] for k in HASH_ARRAYS},
            cell_size=cfg.hash_cell,
        )
        mem.free = FreeSpaceCache.from_arrays({k: arrays[f"f_{k}"] for k in FREE_ARRAYS}, voxel=cfg.free_voxel)
        mem._frames = int(header.get("frames", 0))
        mem._cursor = int(header.get("cursor", 0))
        return mem

    @classmethod
    def from_flat_arrays(
        cls, cfg: CoreConfig, gaussians: dict[str, np.ndarray], free: dict[str, np.ndarray], *, frames: int = 0
    ) -> FlatMemory:
        """A flat view of any memory's ``flat_arrays()`` (the spatial hash built anew)."""
        mem = cls(cfg)
        mem.store = GaussianStore.from_arrays(gaussians, cell_size=cfg.hash_cell)
        mem.free = FreeSpaceCache.from_arrays(free, voxel=cfg.free_voxel)
        mem._frames = frames
        return mem
