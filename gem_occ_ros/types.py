"""Data types shared by every layer: observations in, evidence between predictor and memory, query results out."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Protocol, overload

import numpy as np

from gem_occ_ros.errors import InputError

__all__ = ["LocalEvidence", "MapSource", "Observation", "ObservationGroup", "QueryResult", "validate_pose"]


def validate_pose(T: np.ndarray, *, name: str = "T_world_cam", tol: float = 1e-3) -> np.ndarray:
    """Return ``T`` as a float64 4x4 rigid transform, or raise InputError naming ``name``."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise InputError(f"{name}: expected a 4x4 matrix, got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise InputError(f"{name}: contains NaN or inf")
    R = T[:3, :3]
    if np.abs(R @ R.T - np.eye(3)).max() > tol or np.linalg.det(R) < 0:
        raise InputError(f"{name}: rotation part is not orthonormal with det +1")
    if np.abs(T[3] - (0.0, 0.0, 0.0, 1.0)).max() > tol:
        raise InputError(f"{name}: last row must be [0, 0, 0, 1]")
    return T


@dataclass
class Observation:
    """One posed camera frame.

    Attributes:
        stamp: Time in seconds.
        rgb: (H, W, 3) uint8 RGB image.
        K: 3x3 pinhole intrinsics.
        T_world_cam: 4x4 pose of the camera optical frame (x right, y down, z forward) in the map frame.
        depth: Optional (H, W) float32 metres; 0 or non-finite is invalid.
        semantic: Optional (H, W) uint8 label image (1..11, 0 empty, 255 unknown).
        camera: Name of the camera (namespace) the frame came from.
    """

    stamp: float
    rgb: np.ndarray
    K: np.ndarray
    T_world_cam: np.ndarray
    depth: np.ndarray | None = None
    semantic: np.ndarray | None = None
    camera: str = "camera"

    def validate(self) -> Observation:
        """Check shapes, dtypes and pose; raise InputError naming the bad field. Returns self."""
        rgb = np.asarray(self.rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise InputError(f"rgb: expected (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
        h, w = rgb.shape[:2]
        if h == 0 or w == 0:
            raise InputError("rgb: empty image")
        K = np.asarray(self.K, dtype=np.float64)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            raise InputError(f"K: expected a finite 3x3 matrix, got shape {K.shape}")
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise InputError(f"K: focal lengths must be positive, got fx={K[0, 0]}, fy={K[1, 1]}")
        self.K = K
        self.T_world_cam = validate_pose(self.T_world_cam)
        if not np.isfinite(self.stamp):
            raise InputError(f"stamp: must be finite, got {self.stamp}")
        if self.depth is not None:
            d = np.asarray(self.depth)
            if d.shape != (h, w):
                raise InputError(f"depth: shape {d.shape} does not match rgb {(h, w)}")
            self.depth = d.astype(np.float32, copy=False)
        if self.semantic is not None:
            s = np.asarray(self.semantic)
            if s.shape != (h, w):
                raise InputError(f"semantic: shape {s.shape} does not match rgb {(h, w)}")
            if s.dtype != np.uint8:
                raise InputError(f"semantic: expected uint8 labels, got {s.dtype}")
        return self

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of the image."""
        return int(self.rgb.shape[0]), int(self.rgb.shape[1])


class ObservationGroup(Sequence[Observation]):
    """A pano-centric group: sub-camera observations with one stamp, fused as one observation."""

    def __init__(self, observations: Sequence[Observation]) -> None:
        obs = list(observations)
        if not obs:
            raise InputError("ObservationGroup: needs at least one observation")
        for o in obs:
            if not isinstance(o, Observation):
                raise InputError(f"ObservationGroup: expected Observation items, got {type(o).__name__}")
        self.observations = obs

    @property
    def stamp(self) -> float:
        """Stamp of the group (that of its first member)."""
        return self.observations[0].stamp

    @overload
    def __getitem__(self, i: int) -> Observation: ...
    @overload
    def __getitem__(self, i: slice) -> list[Observation]: ...
    def __getitem__(self, i: int | slice) -> Observation | list[Observation]:
        return self.observations[i]

    def __len__(self) -> int:
        return len(self.observations)

    def __iter__(self) -> Iterator[Observation]:
        return iter(self.observations)


@dataclass
class LocalEvidence:
    """Per-pixel output of the local predictor: what the memory core turns into Gaussian evidence.

    Attributes:
        depth: (H, W) float32 metres (0 where invalid).
        depth_sigma: Optional (H, W) float32 predicted depth std-dev (m); None uses the noise model.
        sem_prob: (H, W, 11) float32 class distribution over labels 1..11 (channel c-1 is class c); an
            all-zero row is a pixel without a label (its depth is evidence, its class is not).
        confidence: (H, W) float32 evidence confidence eta in [0, 1].
        valid: (H, W) bool pixels that carry evidence.
        K: 3x3 intrinsics of these pixel grids.
        T_world_cam: 4x4 pose of the camera optical frame in the map frame.
        stamp: Time in seconds.
    """

    depth: np.ndarray
    sem_prob: np.ndarray
    confidence: np.ndarray
    valid: np.ndarray
    K: np.ndarray
    T_world_cam: np.ndarray
    stamp: float = 0.0
    depth_sigma: np.ndarray | None = None


@dataclass
class QueryResult:
    """Occupancy at query points.

    Attributes:
        state: (N,) uint8 0 UNKNOWN, 1 FREE, 2 OCCUPIED.
        label: (N,) uint8 class 1..11 where OCCUPIED, else 0; ``labels.IGNORE`` (255, unknown) where OCCUPIED
            but no labelled evidence reached the point (geometry seen without a semantic image).
        p_occ: (N,) float32 occupancy probability.
        label_prob: (N,) float32 max of the aggregated semantic distribution, where the share of evidence that
            carried no label counts for no class (0 where none did).
    """

    state: np.ndarray
    label: np.ndarray
    p_occ: np.ndarray
    label_prob: np.ndarray

    def __len__(self) -> int:
        return int(self.state.shape[0])


class MapSource(Protocol):
    """What pictures and metrics read of a map: its bounds and dense box queries (a Mapper, or any Memory)."""

    def bounds(self, *, sigmas: float = 1.0) -> tuple[np.ndarray, np.ndarray] | None:
        """(min, max) corners of the mapped Gaussians widened by ``sigmas``; None while empty."""
        ...

    def query_box(
        self, bbox_min: np.ndarray, bbox_max: np.ndarray, resolution: float
    ) -> tuple[tuple[int, int, int], QueryResult]:
        """Dense query: ((nx, ny, nz), answers in flat order (i*ny + j)*nz + k)."""
        ...
