"""Mapper: the public facade over one map memory (flat or hierarchical), and the map files it writes.

The facade validates every input once, holds the one re-entrant lock (a query from a service thread and an
integrate from the subscriber thread never interleave), owns the predictor, counts frames and keeps the last
integrate's stats. The memory (``gem_occ_ros.memory.Memory``) does the mapping: ``hierarchy.enabled`` picks
the local cache with room submaps (:class:`~gem_occ_ros.hierarchy.memory.HierarchicalMemory`), otherwise
one flat store (:class:`~gem_occ_ros.core.flat.FlatMemory`).

Map files (``core.persistence``, version 3): the header holds ``memory`` (``"flat"`` or ``"hierarchical"``),
the configuration, and ``state``, the memory's own header; the arrays are the memory's own (``g_*``, ``h_*``,
``f_*`` for the flat store; ``hier_*`` for the hierarchy), stored once. Version 2 files load as they are, and
version 1 files too: a flat one from its ``g_* / h_* / f_*`` arrays, a hierarchical one from its ``hierarchy``
section (its flat copy is not read).
"""

from __future__ import annotations

import copy
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from gem_occ_ros.config import MapperConfig
from gem_occ_ros.core.evidence import check_evidence
from gem_occ_ros.core.flat import FlatMemory
from gem_occ_ros.core.persistence import read_map_file, write_map_file
from gem_occ_ros.core.steps import IntegrateStats
from gem_occ_ros.errors import ConfigError, InputError, MapFormatError
from gem_occ_ros.hierarchy.memory import HierarchicalMemory
from gem_occ_ros.kernel_threads import set_kernel_threads
from gem_occ_ros.memory import BoxAnswer, Memory
from gem_occ_ros.types import LocalEvidence, Observation, ObservationGroup, QueryResult

if TYPE_CHECKING:
    from gem_occ_ros.hierarchy.graph import BuildingGraph
    from gem_occ_ros.predictor.base import Predictor

__all__ = ["IntegrateStats", "Mapper", "get_memory", "load_map", "read_map"]


def get_memory(config: MapperConfig) -> Memory:
    """The memory ``config`` selects: hierarchical when ``hierarchy.enabled``, else flat."""
    if config.hierarchy.enabled:
        return HierarchicalMemory(config)
    return FlatMemory(config.mapper)


class Mapper:
    """Online semantic Gaussian occupancy mapper (GEM-Occ).

    Args:
        config: Full configuration; None gives the defaults.
        predictor: The local predictor; None builds ``gem_occ_ros.predictor.get_predictor(config.predictor)``
            on first use.
        memory: The memory to hold (a loaded map); None makes the empty one ``config`` selects.
    """

    def __init__(
        self,
        config: MapperConfig | None = None,
        *,
        predictor: Predictor | None = None,
        memory: Memory | None = None,
    ) -> None:
        if config is not None and not isinstance(config, MapperConfig):
            raise ConfigError(f"config: expected a MapperConfig, got {type(config).__name__}")
        self.config = config or MapperConfig()
        self.config.mapper.validate(prefix="mapper.")
        self._predictor = predictor
        self._lock = threading.RLock()
        set_kernel_threads(self.config.mapper.num_threads)
        self.memory: Memory = memory if memory is not None else get_memory(self.config)
        self.last_stats = IntegrateStats()

    # ------------------------------------------------------------------ integration
    @property
    def predictor(self) -> Predictor:
        """The local predictor (built lazily from ``config.predictor``)."""
        if self._predictor is None:
            from gem_occ_ros.predictor import get_predictor

            self._predictor = get_predictor(self.config.predictor)
        return self._predictor

    @property
    def frames(self) -> int:
        """Observations integrated so far."""
        return self.memory.frames

    def integrate(self, obs: Observation | ObservationGroup) -> IntegrateStats:
        """Integrate one observation or pano-centric group; InputError (map unchanged) on a bad observation."""
        t0 = time.perf_counter()
        evidences = self.predict(obs)
        t_pred = (time.perf_counter() - t0) * 1e3
        stats = self.integrate_evidence(evidences)
        stats.ms["predictor"] = t_pred
        stats.ms["total"] = stats.ms.get("total", 0.0) + t_pred
        return stats

    def predict(self, obs: Observation | ObservationGroup) -> list[LocalEvidence]:
        """Validate ``obs`` and run the predictor on each of its cameras; reads nothing of the memory, so a caller
        may run it outside the lock it integrates under (InputError on a bad observation)."""
        members = list(obs) if isinstance(obs, ObservationGroup) else [obs]
        for o in members:
            if not isinstance(o, Observation):
                raise InputError(f"integrate: expected Observation or ObservationGroup, got {type(o).__name__}")
            o.validate()
        return [self.predictor.predict(o) for o in members]

    def integrate_evidence(self, evidences: list[LocalEvidence] | LocalEvidence) -> IntegrateStats:
        """Fuse the evidence of one observation (all sub-cameras of a group together) into the memory."""
        if isinstance(evidences, LocalEvidence):
            evidences = [evidences]
        if not evidences:
            raise InputError("integrate_evidence: needs at least one LocalEvidence")
        for ev in evidences:
            if not isinstance(ev, LocalEvidence):
                raise InputError(f"integrate_evidence: expected LocalEvidence, got {type(ev).__name__}")
            check_evidence(ev)
            if not np.isfinite(ev.stamp):
                raise InputError("LocalEvidence.stamp: must be finite")
        set_kernel_threads(self.config.mapper.num_threads)
        with self._lock:
            st = self.memory.integrate(evidences)
            self.last_stats = st
            return st

    def maintain(self, *, budget: int | None = None) -> tuple[int, int]:
        """Run one merge / prune pass now (``budget`` Gaussians, default all); returns (merged, pruned)."""
        set_kernel_threads(self.config.mapper.num_threads)
        with self._lock:
            return self.memory.maintain(budget=budget)

    # ------------------------------------------------------------------ queries
    def query(self, points: np.ndarray, *, threads: int | None = None) -> QueryResult:
        """State, label, P_occ and label probability at (N, 3) map-frame points.

        Args:
            points: (N, 3) map-frame points.
            threads: Kernel threads of this query (None: ``mapper.num_threads``).
        """
        set_kernel_threads(self.config.mapper.num_threads if threads is None else threads)
        with self._lock:
            return self.memory.query(points)

    def query_box(
        self,
        bbox_min: np.ndarray,
        bbox_max: np.ndarray,
        resolution: float,
        *,
        exact: bool = False,
        threads: int | None = None,
    ) -> BoxAnswer:
        """Dense query: ((nx, ny, nz), result) with cell (i, j, k) at bbox_min + (idx + 0.5) * resolution and
        flat index (i*ny + j)*nz + k, as the QueryOccupancy service.

        At a resolution of at least ``hierarchy.lod_voxel`` the hierarchical memory answers inactive submaps from
        their level-of-detail summaries (``hierarchy.lod_queries``); ``exact`` asks for the exact answer anyway.
        ``threads`` sets the kernel threads of this query (None: ``mapper.num_threads``).
        """
        set_kernel_threads(self.config.mapper.num_threads if threads is None else threads)
        with self._lock:
            return self.memory.query_box(bbox_min, bbox_max, float(resolution), exact=exact)

    def read_view(self) -> Mapper:
        """A Mapper over a copy of the memory as it is now, sharing this one's configuration and predictor.

        Reads of the copy (queries, bounds, the graph) answer this map as of the call while this one goes on
        integrating: what the node's readers use during the frame in flight (``pipeline.map_access``).
        """
        with self._lock:
            memory = self.memory.read_copy()
        return Mapper(self.config, predictor=self._predictor, memory=memory)

    def submap_graph(self) -> BuildingGraph | None:
        """The building graph of room submaps; None for the flat memory."""
        with self._lock:
            return self.memory.submap_graph()

    # ------------------------------------------------------------------ state
    @property
    def num_gaussians(self) -> int:
        """Gaussians held (every submap included)."""
        return self.memory.num_gaussians

    def bounds(self, *, sigmas: float = 1.0) -> tuple[np.ndarray, np.ndarray] | None:
        """(min, max) corners of the mapped Gaussians widened by ``sigmas`` std-devs; None while empty."""
        with self._lock:
            return self.memory.bounds(sigmas=sigmas)

    def centres_in_box(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """(N, 3) float64 centres of the Gaussians inside [lo, hi): where occupied cells can be."""
        with self._lock:
            return self.memory.centres_in_box(np.asarray(lo, float), np.asarray(hi, float))

    def memory_bytes(self) -> int:
        """Bytes the memory holds in RAM."""
        return self.memory.memory_bytes()

    def stats(self) -> dict[str, Any]:
        """Counters for diagnostics."""
        with self._lock:
            return {
                "frames": self.memory.frames,
                "num_gaussians": self.memory.num_gaussians,
                "memory_bytes": self.memory.memory_bytes(),
                **self.memory.stats(),
                "last": self.last_stats.as_dict(),
            }

    def reset(self) -> None:
        """Forget the whole map (configuration and predictor kept)."""
        with self._lock:
            self.memory.reset()
            self.last_stats = IntegrateStats()

    def save(self, path: str | Path) -> None:
        """Write the map to ``path`` (format in this module's docstring), atomically."""
        with self._lock:
            header, arrays = self.memory.state()
            write_map_file(path, {"memory": self.memory.kind, "config": self.config.to_dict(), "state": header}, arrays)


def read_map(path: str | Path) -> tuple[MapperConfig, dict[str, Any], dict[str, np.ndarray]]:
    """(stored configuration, header, arrays) of a map file; MapFormatError when it is not a valid map."""
    head, arrays = read_map_file(path)
    try:
        if not isinstance(head.get("config"), dict):
            raise TypeError(f"'config' is {type(head.get('config')).__name__}, not an object")
        cfg = MapperConfig.from_dict(head["config"], stored=True)
    except (ConfigError, KeyError, TypeError, ValueError) as exc:
        raise MapFormatError(f"{path}: stored configuration is invalid: {exc}") from exc
    return cfg, head, arrays


def load_map(path: str | Path, *, predictor: Predictor | None = None, flat: bool = False) -> Mapper:
    """A Mapper holding the map saved at ``path``; MapFormatError when the file is not a valid map.

    Args:
        path: The map file.
        predictor: The predictor of the new Mapper (None: built from the stored configuration on first use).
        flat: Load a hierarchical map as a flat view of all its Gaussians and free space.
    """
    cfg, head, arrays = read_map(path)
    kind, state = _memory_section(path, head, cfg)
    try:
        memory: Memory
        if kind == "hierarchical":
            memory = HierarchicalMemory.from_state(cfg, state, arrays)
        else:
            memory = FlatMemory.from_state(cfg.mapper, state, arrays)
    except (KeyError, ValueError, TypeError) as exc:
        raise MapFormatError(f"{path}: {kind} map is invalid: {exc}") from exc
    if flat and kind != "flat":
        gaussians, free = memory.flat_arrays()
        memory = FlatMemory.from_flat_arrays(cfg.mapper, gaussians, free, frames=memory.frames)
    if memory.kind != ("hierarchical" if cfg.hierarchy.enabled else "flat"):
        cfg = copy.deepcopy(cfg)
        cfg.hierarchy.enabled = memory.kind == "hierarchical"
    return Mapper(cfg, predictor=predictor, memory=memory)


def _memory_section(path: str | Path, head: dict[str, Any], cfg: MapperConfig) -> tuple[str, dict[str, Any]]:
    """(memory kind, the memory's own header) of a version 1 or 2 map file."""
    if head.get("version") == 1:
        if "hierarchy" in head and cfg.hierarchy.enabled:
            return "hierarchical", head["hierarchy"]
        state = head.get("state", {})
        if not isinstance(state, dict) or not isinstance(head.get("counts", {}), dict):
            raise MapFormatError(f"{path}: version 1 header's 'state' and 'counts' must be objects")
        return "flat", {"counts": head.get("counts", {}), "frames": state.get("frames", 0), **state}
    kind = head.get("memory")
    if kind not in ("flat", "hierarchical") or not isinstance(head.get("state"), dict):
        raise MapFormatError(f"{path}: header names no memory ('flat' or 'hierarchical'), got {kind!r}")
    return kind, head["state"]
