"""Baselines on the same evidence as GEM-Occ (paper Tables 3-4), each a :class:`FrameMapper`.

- ``per_frame``: a voxel map where the last frame that saw a voxel decides it (its ray marks voxels FREE,
  its depth points mark voxels OCCUPIED with the pixel's label); nothing is fused over time.
- ``pointmap``: pointmap voxel fusion; log-odds voxels (OctoMap's hit / miss, once per frame per voxel)
  with a per-voxel label histogram; OCCUPIED voxels answer their most-voted label.
- ``flat``: GEM-Occ with the flat memory (one Gaussian store, no submaps).
- Ablations of GEM-Occ as configuration switches (:data:`ABLATIONS`): no free-space evidence, no
  confidence weighting, no merge / prune, and voxel-like evidence instead of Gaussian evidence.

The voxel baselines use the same depth (within ``max_range``), labels and poses as the mapper; their free
rays come from every ``free_stride``-th pixel, sampled every half voxel up to one voxel before the hit.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from gem_occ_ros.config import MapperConfig
from gem_occ_ros.eval.peers.base import FrameMapper, camera_points
from gem_occ_ros.eval.peers.voxel_table import VoxelTable, ray_samples, voxel_codes
from gem_occ_ros.labels import STATE_FREE, STATE_OCCUPIED
from gem_occ_ros.mapper import Mapper
from gem_occ_ros.predictor.oracle import OraclePredictor
from gem_occ_ros.types import LocalEvidence, Observation, ObservationGroup, QueryResult

__all__ = [
    "ABLATIONS",
    "BASELINES",
    "GemOccMapper",
    "PerFrameBaseline",
    "PointmapFusionBaseline",
    "UnitConfidencePredictor",
    "gem_config",
    "make_method",
]

LOGODDS_HIT = 0.85  # OctoMap's hit probability 0.7
LOGODDS_MISS = -0.4  # OctoMap's miss probability 0.4


class _VoxelRays:
    """The depth points and free-ray samples of one view, as voxel codes."""

    def __init__(self, obs: Observation, *, resolution: float, max_range: float, stride: int, free_stride: int):
        pts, self.labels = camera_points(obs, stride=stride, max_range=max_range)
        self.hit = voxel_codes(pts, resolution)
        ends, _ = camera_points(obs, stride=free_stride, max_range=max_range)
        origin = np.asarray(obs.T_world_cam, dtype=np.float64)[:3, 3]
        free = voxel_codes(ray_samples(origin, ends, step=0.5 * resolution, stop_short=resolution), resolution)
        self.free = np.setdiff1d(free, self.hit)


class _VoxelBaseline:
    name = "voxel"

    def __init__(
        self, *, resolution: float = 0.05, max_range: float = 5.0, pixel_stride: int = 1, free_stride: int = 2
    ) -> None:
        self.resolution = float(resolution)
        self.max_range = float(max_range)
        self.pixel_stride = int(pixel_stride)
        self.free_stride = int(free_stride)
        self.table = VoxelTable(self.resolution, logodds_min=-2.0, logodds_max=3.5)
        self.insert_ms: list[float] = []

    def _rays(self, obs: Observation) -> _VoxelRays:
        return _VoxelRays(
            obs,
            resolution=self.resolution,
            max_range=self.max_range,
            stride=self.pixel_stride,
            free_stride=self.free_stride,
        )

    def _fuse(self, rays: _VoxelRays) -> None:
        raise NotImplementedError

    def integrate(self, views: Sequence[Observation]) -> None:
        """Fuse every view of one viewpoint."""
        t = time.perf_counter()
        for o in views:
            self._fuse(self._rays(o))
        self.insert_ms.append((time.perf_counter() - t) * 1e3)

    def _states(self, codes: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def query(self, points: np.ndarray) -> QueryResult:
        """State and label at world points."""
        codes = voxel_codes(np.asarray(points, dtype=np.float64).reshape(-1, 3), self.resolution)
        state = self._states(codes)
        occ = state == STATE_OCCUPIED
        label = np.where(occ, self.table.majority_label(codes), 0).astype(np.uint8)
        return QueryResult(
            state=state, label=label, p_occ=self.table.probabilities(codes), label_prob=occ.astype(np.float32)
        )

    def memory_bytes(self) -> int:
        """Bytes of the voxel table."""
        return self.table.memory_bytes()


class PerFrameBaseline(_VoxelBaseline):
    """The last prediction wins: each frame overwrites the state and label of every voxel it sees."""

    name = "per-frame"

    def _fuse(self, rays: _VoxelRays) -> None:
        self.table.set_state(rays.free, STATE_FREE)
        self.table.set_state(rays.hit, STATE_OCCUPIED)
        self.table.set_labels(rays.hit, rays.labels)

    def _states(self, codes: np.ndarray) -> np.ndarray:
        return self.table.states(codes, from_logodds=False)


class PointmapFusionBaseline(_VoxelBaseline):
    """Pointmap voxel fusion: log-odds voxels and per-voxel label histograms."""

    name = "pointmap fusion"

    def _fuse(self, rays: _VoxelRays) -> None:
        self.table.add_logodds(rays.free, LOGODDS_MISS)
        self.table.add_logodds(rays.hit, LOGODDS_HIT)
        self.table.add_labels(rays.hit, rays.labels)

    def _states(self, codes: np.ndarray) -> np.ndarray:
        return self.table.states(codes, from_logodds=True)


class UnitConfidencePredictor:
    """The oracle predictor with every pixel's confidence set to 1 (the "no confidence weighting" ablation)."""

    def __init__(self, config: MapperConfig) -> None:
        self._oracle = OraclePredictor(config.predictor)

    def predict(self, obs: Observation) -> LocalEvidence:
        """Oracle evidence, confidence 1 everywhere."""
        ev = self._oracle.predict(obs)
        return replace(ev, confidence=np.ones_like(ev.confidence))


class GemOccMapper:
    """GEM-Occ (a :class:`~gem_occ_ros.mapper.Mapper`) driven as a :class:`FrameMapper`."""

    def __init__(self, config: MapperConfig, *, name: str = "GEM-Occ", unit_confidence: bool = False) -> None:
        self.name = name
        self.mapper = Mapper(config, predictor=UnitConfidencePredictor(config) if unit_confidence else None)
        self.insert_ms: list[float] = []

    def integrate(self, views: Sequence[Observation]) -> None:
        """Integrate one viewpoint (a group when it has several cameras)."""
        obs: Observation | ObservationGroup = views[0] if len(views) == 1 else ObservationGroup(list(views))
        st = self.mapper.integrate(obs)
        self.insert_ms.append(float(st.ms.get("total", 0.0)))

    def query(self, points: np.ndarray) -> QueryResult:
        """The mapper's point query."""
        return self.mapper.query(np.asarray(points, dtype=np.float64).reshape(-1, 3))

    def memory_bytes(self) -> int:
        """The mapper's memory."""
        return int(self.mapper.memory_bytes())


def gem_config(*, flat: bool = False) -> MapperConfig:
    """Default configuration with the oracle predictor (evidence straight from the frames)."""
    cfg = MapperConfig()
    cfg.predictor.mode = "oracle"
    cfg.hierarchy.enabled = not flat
    return cfg


def _no_free(cfg: MapperConfig) -> None:
    # No visibility decrement of Gaussians and no query answered FREE from the ray cache.
    cfg.mapper.dl_free = 0.0
    cfg.mapper.free_min_count = 1 << 30


def _no_maintenance(cfg: MapperConfig) -> None:
    cfg.mapper.maintenance_period = 0


def _voxel_evidence(cfg: MapperConfig) -> None:
    # Evidence as isotropic voxel-sized blobs binned per 5 cm voxel: no footprint or depth-noise shape.
    half = 0.025
    cfg.mapper.min_sigma = half
    cfg.mapper.min_sigma_par = half
    cfg.mapper.max_sigma = half
    cfg.mapper.insert_voxel = 2 * half


ABLATIONS: dict[str, tuple[str, Callable[[MapperConfig], None] | None]] = {
    "no_free_space": ("w/o free-space ray evidence", _no_free),
    "no_confidence": ("w/o confidence-weighted fusion", None),
    "no_merge_prune": ("w/o pruning / merging", _no_maintenance),
    "voxel_evidence": ("w/ voxel-like evidence (isotropic 5 cm)", _voxel_evidence),
}
"""Ablation key -> (display name, configuration switch; None where the switch is in the evidence)."""

BASELINES = ("per_frame", "pointmap", "flat")


def make_method(key: str, *, resolution: float = 0.05) -> FrameMapper:
    """A fresh mapper: ``gem_occ``, a baseline (:data:`BASELINES`) or ``ablation:<key>`` (:data:`ABLATIONS`)."""
    max_range = MapperConfig().mapper.max_range
    if key == "gem_occ":
        return GemOccMapper(gem_config())
    if key == "flat":
        return GemOccMapper(gem_config(flat=True), name="GEM-Occ flat memory")
    if key == "per_frame":
        return PerFrameBaseline(resolution=resolution, max_range=max_range)
    if key == "pointmap":
        return PointmapFusionBaseline(resolution=resolution, max_range=max_range)
    if key.startswith("ablation:") and key[9:] in ABLATIONS:
        title, switch = ABLATIONS[key[9:]]
        cfg = gem_config()
        if switch is not None:
            switch(cfg)
        return GemOccMapper(cfg, name=f"GEM-Occ {title}", unit_confidence=key == "ablation:no_confidence")
    from gem_occ_ros.errors import InputError

    raise InputError(f"unknown method {key!r}: gem_occ, {', '.join(BASELINES)}, ablation:<{'|'.join(ABLATIONS)}>")
