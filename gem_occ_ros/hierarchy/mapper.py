"""HierarchicalMapper: the core Mapper with its flat memory replaced by the HierarchicalMemory.

Until ``core.Mapper`` delegates by itself when ``config.hierarchy.enabled`` (the hook described in
``docs/hierarchy.md``), this subclass is that delegation: same public API (integrate, query, query_box,
save, stats, reset, ...), plus ``submap_graph()`` and ``hierarchy`` for the node. Saved maps also carry the
flat arrays (all Gaussians, full precision, and the merged free space), so ``core.load_map`` still reads them
as a flat map; :func:`load_hierarchical_map` restores the hierarchy.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from gem_occ_ros.config import MapperConfig
from gem_occ_ros.core.freespace import FreeSpaceCache
from gem_occ_ros.core.mapper import Mapper, read_map
from gem_occ_ros.core.persistence import write_map_file
from gem_occ_ros.core.steps import IntegrateStats
from gem_occ_ros.core.store import FIELDS, GaussianStore
from gem_occ_ros.errors import MapFormatError
from gem_occ_ros.hierarchy.graph import BuildingGraph
from gem_occ_ros.hierarchy.memory import HierarchicalMemory, Scope
from gem_occ_ros.types import LocalEvidence, QueryResult

__all__ = ["HierarchicalMapper", "hierarchical_mapper_from_file", "load_hierarchical_map", "write_hierarchical_map"]


class HierarchicalMapper(Mapper):
    """Mapper whose memory is a :class:`HierarchicalMemory` (args as ``Mapper``)."""

    def __init__(self, config: MapperConfig | None = None, *, predictor: Any = None) -> None:
        super().__init__(config, predictor=predictor)
        self.hierarchy = HierarchicalMemory(self.config)

    def _integrate(self, evidences: list[LocalEvidence]) -> IntegrateStats:
        st = self.hierarchy.integrate(evidences)
        self.frames = self.hierarchy.frames
        self.last_stats = st
        return st

    def maintain(self, *, budget: int | None = None) -> tuple[int, int]:
        with self._lock:
            return self.hierarchy.maintain(budget=budget)

    def query(self, points: np.ndarray, *, scope: Scope = None) -> QueryResult:  # type: ignore[override]
        with self._lock:
            return self.hierarchy.query(points, scope=scope)

    def query_box(  # type: ignore[override]
        self, bbox_min: np.ndarray, bbox_max: np.ndarray, resolution: float, *, scope: Scope = None
    ) -> tuple[tuple[int, int, int], QueryResult]:
        with self._lock:
            return self.hierarchy.query_box(bbox_min, bbox_max, float(resolution), scope=scope)

    def submap_graph(self) -> BuildingGraph:
        with self._lock:
            return self.hierarchy.submap_graph()

    def bounds(self, *, sigmas: float = 1.0) -> tuple[np.ndarray, np.ndarray] | None:
        """Union of the local cache's bounds and every submap's bounds; None while empty."""
        with self._lock:
            boxes = [self.hierarchy.cache.bounds(sigmas=sigmas)]
            boxes += [(sm.lo, sm.hi) for sm in self.hierarchy.submaps.values() if np.all(sm.hi >= sm.lo)]
            boxes = [b for b in boxes if b is not None]
            if not boxes:
                return None
            return np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)

    def centres_in_box(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Centres in [lo, hi) from the local cache and every inactive submap whose bounds touch the box."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        with self._lock:
            parts = [self.hierarchy.cache.mu.astype(np.float64)]
            for sm in self.hierarchy.submaps.values():
                if sm.gaussians is not None and sm.touches(lo, hi):
                    parts.append(sm.gaussians.select(lo, hi, fields=("mu",))["mu"].astype(np.float64))
        mu = np.concatenate(parts)
        return mu[np.all((mu >= lo) & (mu < hi), axis=1)]

    @property
    def num_gaussians(self) -> int:
        return self.hierarchy.num_gaussians

    def memory_bytes(self) -> int:
        return self.hierarchy.memory_bytes()

    def stats(self) -> dict[str, Any]:
        with self._lock:
            h = self.hierarchy.stats()
            return {
                "frames": self.frames,
                "num_gaussians": h["num_gaussians"],
                "free_voxels": len(self.hierarchy.free),
                "memory_bytes": h["memory_bytes"],
                "bytes_per_gaussian": self.hierarchy.cache.bytes_per_gaussian(),
                "hierarchy": h,
                "last": self.last_stats.as_dict(),
            }

    def reset(self) -> None:
        with self._lock:
            super().reset()
            self.hierarchy.reset()

    def save(self, path: str | Path) -> None:
        """Write the map: the hierarchy's state plus flat arrays that ``core.load_map`` reads."""
        with self._lock:
            write_hierarchical_map(path, self.config, self.hierarchy, frames=self.frames)


def write_hierarchical_map(
    path: str | Path, config: MapperConfig, memory: HierarchicalMemory, *, frames: int | None = None
) -> None:
    """Write ``memory`` as a map file: its state (section ``hierarchy``, arrays ``hier_*``) and the flat
    ``g_* / h_* / f_*`` arrays of all its Gaussians and free space, so a flat Mapper reads it too."""
    header, arrays = memory.state()
    flat = _flat_arrays(memory)
    arrays.update({f"g_{k}": v for k, v in flat["gaussians"].items()})
    store = GaussianStore.from_arrays(flat["gaussians"], cell_size=config.mapper.hash_cell)
    arrays.update({f"h_{k}": v for k, v in store.hash_state().items()})
    arrays.update({f"f_{k}": v for k, v in flat["free"].items()})
    write_map_file(
        path,
        {
            "config": config.to_dict(),
            "counts": {"gaussians": len(flat["gaussians"]["mu"]), "free_voxels": len(flat["free"]["keys"])},
            "state": {"frames": memory.frames if frames is None else frames, "cursor": 0},
            "hierarchy": header,
        },
        arrays,
    )


def _flat_arrays(h: HierarchicalMemory) -> dict[str, dict[str, np.ndarray]]:
    parts = [h.cache.arrays()] + [s.gaussians.to_arrays() for s in h.submaps.values() if s.gaussians is not None]
    gaussians = {k: np.concatenate([p[k] for p in parts]).astype(dt) for k, (_, dt) in FIELDS.items()}
    free = FreeSpaceCache.from_arrays(h.free.arrays(), voxel=h.free.voxel)
    for s in h.submaps.values():
        if s.free is not None:
            free.extend(FreeSpaceCache.from_arrays(s.free.to_arrays(), voxel=h.free.voxel))
    return {"gaussians": gaussians, "free": free.arrays()}


def load_hierarchical_map(path: str | Path, *, predictor: Any = None) -> HierarchicalMapper:
    """A HierarchicalMapper with the map saved at ``path`` (by ``HierarchicalMapper.save``)."""
    cfg, head, arrays = read_map(path)
    return hierarchical_mapper_from_file(path, cfg, head, arrays, predictor=predictor)


def hierarchical_mapper_from_file(
    path: str | Path, cfg: MapperConfig, head: dict[str, Any], arrays: dict[str, np.ndarray], *, predictor: Any = None
) -> HierarchicalMapper:
    """A HierarchicalMapper from the already-read contents of a map file (``core.load_map`` dispatches here)."""
    if "hierarchy" not in head:
        raise MapFormatError(f"{path}: not a hierarchical map (no 'hierarchy' section)")
    m = HierarchicalMapper(cfg, predictor=predictor)
    try:
        m.hierarchy = HierarchicalMemory.from_state(cfg, head["hierarchy"], arrays)
    except (KeyError, ValueError, TypeError) as exc:
        raise MapFormatError(f"{path}: hierarchy section is invalid: {exc}") from exc
    m.frames = m.hierarchy.frames
    return m
