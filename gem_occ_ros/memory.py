"""The Memory protocol: what the :class:`~gem_occ_ros.mapper.Mapper` facade needs of a map memory.

Two implementations: the flat store (:class:`gem_occ_ros.core.flat.FlatMemory`) and the local cache with room
submaps (:class:`gem_occ_ros.hierarchy.memory.HierarchicalMemory`). A memory does no locking and no input
validation; the facade does both, once, for either memory.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from gem_occ_ros.core.steps import IntegrateStats
from gem_occ_ros.types import LocalEvidence, QueryResult

if TYPE_CHECKING:
    from gem_occ_ros.hierarchy.graph import BuildingGraph

__all__ = ["BoxAnswer", "FlatArrays", "Memory"]

BoxAnswer = tuple[tuple[int, int, int], QueryResult]
"""A dense query's ((nx, ny, nz), result): cell (i, j, k) at bbox_min + (idx + 0.5) * resolution, flat index
(i*ny + j)*nz + k, as the QueryOccupancy service."""

FlatArrays = tuple[dict[str, np.ndarray], dict[str, np.ndarray]]
"""(Gaussian fields as ``core.store.FIELDS``, free-space arrays as ``FreeSpaceCache.arrays()``) of a whole map."""


class Memory(Protocol):
    """A GEM-Occ map memory M = (G_occ, R_free)."""

    kind: str
    """``"flat"`` or ``"hierarchical"``: the ``memory`` entry of a saved map's header."""

    @property
    def frames(self) -> int:
        """Observations integrated so far."""
        ...

    @property
    def num_gaussians(self) -> int:
        """Gaussians held (all submaps included)."""
        ...

    def integrate(self, evidences: Sequence[LocalEvidence]) -> IntegrateStats:
        """Fuse one observation (every sub-camera of a group together); evidence is already checked."""
        ...

    def maintain(self, *, budget: int | None = None) -> tuple[int, int]:
        """One merge / prune pass over ``budget`` Gaussians (None: all); (merged, pruned)."""
        ...

    def query(self, points: np.ndarray) -> QueryResult:
        """State, label, P_occ and label probability at (N, 3) float64 map-frame points."""
        ...

    def query_box(
        self, bbox_min: np.ndarray, bbox_max: np.ndarray, resolution: float, *, exact: bool = False
    ) -> BoxAnswer:
        """Dense query of the box on a grid of ``resolution``; ``exact`` bypasses any level of detail."""
        ...

    def bounds(self, *, sigmas: float = 1.0) -> tuple[np.ndarray, np.ndarray] | None:
        """(min, max) corners of the mapped Gaussians widened by ``sigmas``; None while empty."""
        ...

    def centres_in_box(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """(N, 3) float64 centres of the Gaussians inside [lo, hi)."""
        ...

    def memory_bytes(self) -> int:
        """Bytes the memory holds in RAM."""
        ...

    def stats(self) -> dict[str, Any]:
        """Counters for diagnostics: at least ``free_voxels`` and ``bytes_per_gaussian``."""
        ...

    def reset(self) -> None:
        """Forget the whole map."""
        ...

    def read_copy(self) -> Memory:
        """A copy that answers every read as this memory does now, while this one goes on integrating (the
        node's read views); configuration sections are shared, so run-time settings reach the copy."""
        ...

    def submap_graph(self) -> BuildingGraph | None:
        """The building graph of room submaps; None for a memory without submaps."""
        ...

    def flat_arrays(self) -> FlatArrays:
        """Every Gaussian and free voxel as flat arrays (a flat view of the whole map)."""
        ...

    def state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """(JSON header, named arrays) that restore this memory exactly; see ``gem_occ_ros.mapper``."""
        ...
