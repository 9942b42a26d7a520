"""Mapper: the GEM-Occ memory M = (G_occ, R_free) behind the public API (flat, one store).

Per observation (a single frame or a pano-centric group fused as one observation):
predictor -> evidence Gaussians -> free-space evidence on the memory as it was (projective beta, max over the
group's sub-cameras, plus rays into the free cache) -> match + fuse + insert -> merge / prune every
``maintenance_period`` observations, ``maintenance_budget`` Gaussians at a time.

Thread safety: every public method takes one re-entrant lock, so a query from a service thread and an
integrate from the subscriber thread never interleave (the query waits for the frame, and vice versa).
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import numba as nb
import numpy as np

from gem_occ_ros.config import MapperConfig
from gem_occ_ros.core.evidence import check_evidence
from gem_occ_ros.core.freespace import FreeSpaceCache
from gem_occ_ros.core.maintenance import maintain
from gem_occ_ros.core.persistence import read_map_file, write_map_file
from gem_occ_ros.core.query import query_box, query_points
from gem_occ_ros.core.steps import IntegrateStats, apply_free_space, fuse_observation, lift_observation
from gem_occ_ros.core.store import FIELDS, GaussianStore
from gem_occ_ros.errors import ConfigError, InputError, MapFormatError
from gem_occ_ros.types import LocalEvidence, Observation, ObservationGroup, QueryResult

__all__ = ["IntegrateStats", "Mapper", "load_map", "read_map"]

_HASH = ("cell_of", "next", "keys", "heads")


class Mapper:
    """Online semantic Gaussian occupancy mapper (GEM-Occ).

    Args:
        config: Full configuration; None gives the defaults.
        predictor: Object with ``predict(obs) -> LocalEvidence``; None builds
            ``gem_occ_ros.predictor.get_predictor(config.predictor)`` on first use.
    """

    def __new__(cls, config: MapperConfig | None = None, *, predictor: Any = None) -> Mapper:
        # The public Mapper(cfg) is hierarchical when the configuration says so (the default); the flat
        # memory stays available as ``hierarchy.enabled: false``. Imported here: the hierarchy imports the core.
        if cls is Mapper and (config or MapperConfig()).hierarchy.enabled:
            from gem_occ_ros.hierarchy.mapper import HierarchicalMapper

            return super().__new__(HierarchicalMapper)
        return super().__new__(cls)

    def __init__(self, config: MapperConfig | None = None, *, predictor: Any = None) -> None:
        if config is not None and not isinstance(config, MapperConfig):
            raise ConfigError(f"config: expected a MapperConfig, got {type(config).__name__}")
        self.config = config or MapperConfig()
        self.config.mapper.validate(prefix="mapper.")
        self.cfg = self.config.mapper
        self._predictor = predictor
        self._lock = threading.RLock()
        nb.set_num_threads(max(1, min(self.cfg.num_threads, nb.config.NUMBA_NUM_THREADS)))
        self.store = GaussianStore(self.cfg.hash_cell)
        self.free = FreeSpaceCache(self.cfg.free_voxel)
        self.frames = 0
        self._cursor = 0
        self.last_stats = IntegrateStats()

    # ------------------------------------------------------------------ integration
    @property
    def predictor(self) -> Any:
        """The local predictor (built lazily from ``config.predictor``)."""
        if self._predictor is None:
            from gem_occ_ros.predictor import get_predictor

            self._predictor = get_predictor(self.config.predictor)
        return self._predictor

    def integrate(self, obs: Observation | ObservationGroup) -> IntegrateStats:
        """Integrate one observation or pano-centric group; InputError (map unchanged) on a bad observation."""
        members = list(obs) if isinstance(obs, ObservationGroup) else [obs]
        for o in members:
            if not isinstance(o, Observation):
                raise InputError(f"integrate: expected Observation or ObservationGroup, got {type(o).__name__}")
            o.validate()
        t0 = time.perf_counter()
        evidences = [self.predictor.predict(o) for o in members]
        t_pred = (time.perf_counter() - t0) * 1e3
        stats = self.integrate_evidence(evidences)
        stats.ms["predictor"] = t_pred
        stats.ms["total"] = stats.ms.get("total", 0.0) + t_pred
        return stats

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
        with self._lock:
            return self._integrate(evidences)

    def _integrate(self, evidences: list[LocalEvidence]) -> IntegrateStats:
        cfg = self.cfg
        st = IntegrateStats()
        obs = lift_observation(evidences, cfg, st)
        apply_free_space(self.store, self.free, obs, cfg, st)
        fuse_observation(self.store, obs, cfg, st)

        self.frames += 1
        t = time.perf_counter()
        if cfg.maintenance_period and self.frames % cfg.maintenance_period == 0:
            mst = maintain(self.store, cfg, cursor=self._cursor)
            self._cursor, st.merged, st.pruned = mst.cursor, mst.merged, mst.pruned
        st.ms["maintenance"] = _lap(t)
        st.ms["total"] = sum(st.ms.values())
        st.num_gaussians = self.store.n
        self.last_stats = st
        return st

    def maintain(self, *, budget: int | None = None) -> tuple[int, int]:
        """Run one merge / prune pass now (``budget`` Gaussians, default all); returns (merged, pruned)."""
        with self._lock:
            mst = maintain(self.store, self.cfg, cursor=self._cursor, budget=budget or max(self.store.n, 1))
            self._cursor = mst.cursor
            return mst.merged, mst.pruned

    # ------------------------------------------------------------------ queries
    def query(self, points: np.ndarray) -> QueryResult:
        """State, label, P_occ and label probability at (N, 3) map-frame points."""
        with self._lock:
            return query_points(self.store, self.free, points, self.cfg)

    def query_box(
        self, bbox_min: np.ndarray, bbox_max: np.ndarray, resolution: float
    ) -> tuple[tuple[int, int, int], QueryResult]:
        """Dense query: ((nx, ny, nz), result) with cell (i, j, k) at bbox_min + (idx + 0.5) * resolution and
        flat index (i*ny + j)*nz + k, as the QueryOccupancy service."""
        with self._lock:
            return query_box(self.store, self.free, bbox_min, bbox_max, float(resolution), self.cfg)

    # ------------------------------------------------------------------ state
    @property
    def num_gaussians(self) -> int:
        return self.store.n

    def bounds(self, *, sigmas: float = 1.0) -> tuple[np.ndarray, np.ndarray] | None:
        """(min, max) corners of the mapped Gaussians widened by ``sigmas`` std-devs; None while empty."""
        with self._lock:
            return self.store.bounds(sigmas=sigmas)

    def centres_in_box(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """(N, 3) float64 centres of the Gaussians inside [lo, hi): where occupied cells can be."""
        with self._lock:
            mu = self.store.mu.astype(np.float64)
        return mu[np.all((mu >= lo) & (mu < hi), axis=1)]

    def memory_bytes(self) -> int:
        """Bytes of the Gaussian store (with its hash) and the free-space cache."""
        return self.store.memory_bytes() + self.free.memory_bytes()

    def stats(self) -> dict[str, Any]:
        """Counters for diagnostics."""
        with self._lock:
            return {
                "frames": self.frames,
                "num_gaussians": self.store.n,
                "free_voxels": len(self.free),
                "memory_bytes": self.memory_bytes(),
                "bytes_per_gaussian": self.store.bytes_per_gaussian(),
                "last": self.last_stats.as_dict(),
            }

    def reset(self) -> None:
        """Forget the whole map (configuration and predictor kept)."""
        with self._lock:
            self.store.clear()
            self.free.clear()
            self.frames = 0
            self._cursor = 0
            self.last_stats = IntegrateStats()

    def save(self, path: str | Path) -> None:
        """Write the map to ``path`` (format in ``core.persistence``), atomically."""
        with self._lock:
            arrays = {f"g_{k}": v for k, v in self.store.arrays().items()}
            arrays.update({f"h_{k}": v for k, v in self.store.hash_state().items()})
            arrays.update({f"f_{k}": v for k, v in self.free.arrays().items()})
            header = {
                "config": self.config.to_dict(),
                "counts": {"gaussians": self.store.n, "free_voxels": len(self.free)},
                "state": {"frames": self.frames, "cursor": self._cursor},
            }
            write_map_file(path, header, arrays)


def read_map(path: str | Path) -> tuple[MapperConfig, dict[str, Any], dict[str, np.ndarray]]:
    """(stored configuration, header, arrays) of a map file; MapFormatError when it is not a valid map."""
    head, arrays = read_map_file(path)
    try:
        cfg = MapperConfig.from_dict(head["config"])
    except (ConfigError, KeyError, TypeError) as exc:
        raise MapFormatError(f"{path}: stored configuration is invalid: {exc}") from exc
    return cfg, head, arrays


def load_map(path: str | Path, *, predictor: Any = None) -> Mapper:
    """A Mapper holding the map saved at ``path``; MapFormatError when the file is not a valid map."""
    cfg, head, arrays = read_map(path)
    if "hierarchy" in head and cfg.hierarchy.enabled:
        from gem_occ_ros.hierarchy.mapper import hierarchical_mapper_from_file

        return hierarchical_mapper_from_file(path, cfg, head, arrays, predictor=predictor)
    n = int(head.get("counts", {}).get("gaussians", -1))
    names = [f"g_{k}" for k in FIELDS] + [f"h_{k}" for k in _HASH] + [f"f_{k}" for k in ("keys", "counts", "masks")]
    missing = [k for k in names if k not in arrays]
    if missing:
        raise MapFormatError(f"{path}: missing arrays {missing}")
    for k, (shape, dt) in FIELDS.items():
        a = arrays[f"g_{k}"]
        if a.shape != (n, *shape) or a.dtype != np.dtype(dt):
            raise MapFormatError(f"{path}: array g_{k} has shape {a.shape} {a.dtype}, expected {(n, *shape)} {dt}")
    # The flat arrays (every file has them, hierarchical ones too) load into the flat memory.
    cfg.hierarchy.enabled = False
    m = Mapper(cfg, predictor=predictor)
    try:
        m.store = GaussianStore.from_state(
            {k: arrays[f"g_{k}"] for k in FIELDS},
            {k: arrays[f"h_{k}"] for k in _HASH},
            cell_size=cfg.mapper.hash_cell,
        )
    except ValueError as exc:
        raise MapFormatError(f"{path}: {exc}") from exc
    m.free = FreeSpaceCache.from_arrays(
        {"keys": arrays["f_keys"], "counts": arrays["f_counts"], "masks": arrays["f_masks"]},
        voxel=cfg.mapper.free_voxel,
    )
    state = head.get("state", {})
    m.frames = int(state.get("frames", 0))
    m._cursor = int(state.get("cursor", 0))
    return m


def _lap(t0: float) -> float:
    return (time.perf_counter() - t0) * 1e3
