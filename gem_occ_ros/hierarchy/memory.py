"""HierarchicalMemory: local cache + room-level submaps + building graph, behind the Memory protocol.

The memory is a composition of one shared state (``hierarchy.state``) and the modules of its jobs:

- ``integration``: one observation into the cache, and glimpses of inactive submaps;
- ``paging``: submaps into and out of the cache, the memory budget;
- ``resegment``: room segmentation and the identity of submaps across segmentations;
- ``topology``: the building graph (openings, crossings, floor levels);
- ``queries``: point and dense box queries, bounds, centres;
- ``persistence``: the map-file state and a flat view of the whole map.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import numpy as np

from gem_occ_ros.config import MapperConfig
from gem_occ_ros.core.maintenance import maintain
from gem_occ_ros.core.steps import IntegrateStats
from gem_occ_ros.hierarchy import integration, lod, lod_query, persistence, queries, resegment, topology
from gem_occ_ros.hierarchy.graph import BuildingGraph
from gem_occ_ros.hierarchy.state import Event, HierarchyState
from gem_occ_ros.memory import BoxAnswer, FlatArrays
from gem_occ_ros.types import LocalEvidence, QueryResult

__all__ = ["HierarchicalMemory"]


class HierarchicalMemory:
    """The hierarchical GEM-Occ memory (local cache, room submaps, building graph); a ``Memory``.

    Args:
        config: The full configuration (sections ``mapper`` and ``hierarchy`` are used).
    """

    kind = "hierarchical"

    def __init__(self, config: MapperConfig) -> None:
        self.config = config
        self.shared = HierarchyState.empty(config.mapper, config.hierarchy)

    def reset(self) -> None:
        """Forget the whole map (the folder of offloaded submaps is kept for reuse)."""
        old = self.shared
        self.shared = HierarchyState.empty(old.cfg, old.hcfg)
        self.shared.offload_tmp = old.offload_tmp

    def read_copy(self) -> HierarchicalMemory:
        """A deep copy sharing the configuration, the folder of offloaded submaps (a copied TemporaryDirectory
        would delete it when the copy goes) and the level-of-detail shelf (``LodShelf`` copies as itself); the
        LRU of decoded inactive submaps starts empty (a cache, refilled by the copy's own queries)."""
        s = self.shared
        shared: dict[int, object] = {id(x): x for x in (self.config, s.cfg, s.hcfg, s.offload_tmp) if x is not None}
        shared[id(s.decoded)] = {}
        return copy.deepcopy(self, shared)

    # ------------------------------------------------------------------ counters
    @property
    def frames(self) -> int:
        """Observations integrated so far."""
        return self.shared.frames

    @property
    def num_gaussians(self) -> int:
        """Gaussians in the cache and in every inactive submap."""
        return self.shared.num_gaussians

    @property
    def events(self) -> list[Event]:
        """What happened to submaps (deactivate, offload, coarsen, split, merge), in order."""
        return self.shared.events

    def memory_bytes(self) -> int:
        """Resident bytes: cache store, compact submaps, free cache and the segmentation bookkeeping."""
        return self.shared.memory_bytes()

    def explored_area(self) -> float:
        """Floor area (m^2) of the observed free space, summed over submaps."""
        return float(sum(sm.area for sm in self.shared.submaps.values()))

    def hierarchy_stats(self) -> dict[str, Any]:
        """Counters of the hierarchy: submaps, cache, edges, explored area, memory."""
        s = self.shared
        area = self.explored_area()
        mem = self.memory_bytes()
        return {
            "submaps": len(s.submaps),
            "active_submaps": len(s.active_ids),
            "cache_gaussians": s.cache.n,
            "num_gaussians": s.num_gaussians,
            "edges": len(s.edges),
            "explored_area_m2": area,
            "memory_bytes": mem,
            "mb_per_m2": mem / 1e6 / area if area > 0 else 0.0,
            "lod_bytes": sum(sm.lod.memory_bytes() for sm in s.submaps.values() if sm.lod is not None),
            "lod_refresh_ms": round(s.lod_ms, 1),
            "offloaded_submaps": sum(
                1 for sm in s.submaps.values() if sm.gaussians is not None and sm.gaussians.offloaded
            ),
        }

    def stats(self) -> dict[str, Any]:
        """Counters for diagnostics; ``hierarchy`` holds :meth:`hierarchy_stats`."""
        h = self.hierarchy_stats()
        return {
            "num_gaussians": h["num_gaussians"],
            "free_voxels": len(self.shared.free),
            "memory_bytes": h["memory_bytes"],
            "bytes_per_gaussian": self.shared.cache.bytes_per_gaussian(),
            "hierarchy": h,
        }

    def owner(self, points: np.ndarray) -> np.ndarray:
        """Submap id owning each (N, 3) point by the latest segmentation (0 = none yet)."""
        return self.shared.owner(points)

    # ------------------------------------------------------------------ map updates
    def integrate(self, evidences: Sequence[LocalEvidence]) -> IntegrateStats:
        """Fuse one observation (all sub-cameras of a group) into the local cache."""
        return integration.integrate(self.shared, list(evidences))

    def maintain(self, *, budget: int | None = None) -> tuple[int, int]:
        """One merge / prune pass over the local cache; returns (merged, pruned)."""
        s = self.shared
        mst = maintain(s.cache, s.cfg, cursor=s.cursor, budget=budget or max(s.cache.n, 1))
        s.cursor = mst.cursor
        return mst.merged, mst.pruned

    def resegment(self) -> None:
        """Re-segment the explored space into rooms now; carry ids over, split / merge, move Gaussians."""
        resegment.resegment(self.shared)
        lod.after_observation(self.shared)

    # ------------------------------------------------------------------ reads
    def query(self, points: np.ndarray) -> QueryResult:
        """State, label, P_occ and label probability at (N, 3) points; visits only submaps near them."""
        return queries.query(self.shared, points)

    def query_box(
        self, bbox_min: np.ndarray, bbox_max: np.ndarray, resolution: float, *, exact: bool = False
    ) -> BoxAnswer:
        """Dense query with the contract's layout (flat index (i*ny + j)*nz + k), assembled from chunks.

        At a resolution >= ``hierarchy.lod_voxel`` (with ``lod_queries``) inactive submaps are read from their
        level-of-detail summaries (``hierarchy.lod_query``) unless ``exact``; otherwise every cell is exact.
        """
        if lod_query.applies(self.shared, resolution, exact=exact):
            return lod_query.query_box(self.shared, bbox_min, bbox_max, resolution)
        return queries.query_box(self.shared, bbox_min, bbox_max, resolution)

    def bounds(self, *, sigmas: float = 1.0) -> tuple[np.ndarray, np.ndarray] | None:
        """Union of the local cache's bounds and every submap's bounds; None while empty."""
        return queries.bounds(self.shared, sigmas=sigmas)

    def centres_in_box(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """(N, 3) float64 centres in [lo, hi) of the cache and of every inactive submap touching the box."""
        return queries.centres_in_box(self.shared, lo, hi)

    def submap_graph(self) -> BuildingGraph:
        """The building graph: one node per submap, one edge per opening / traversal."""
        return topology.submap_graph(self.shared)

    # ------------------------------------------------------------------ persistence
    def flat_arrays(self) -> FlatArrays:
        """Every Gaussian (cache and submaps) and the merged free voxels of the whole map, as flat arrays."""
        return persistence.flat_arrays(self.shared)

    def state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """(header, arrays) for the map file: cache, compact submaps, free cache, graph, segmentation."""
        return persistence.dump(self.shared)

    @classmethod
    def from_state(
        cls, config: MapperConfig, header: dict[str, Any], arrays: dict[str, np.ndarray]
    ) -> HierarchicalMemory:
        """Inverse of :meth:`state`; MapFormatError when parts are missing."""
        mem = cls(config)
        persistence.restore(mem.shared, header, arrays)
        return mem
