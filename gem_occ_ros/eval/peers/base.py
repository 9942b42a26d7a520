"""What every mapper of a benchmark offers (GEM-Occ, baselines, peers) and the helpers peers share."""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from typing import Protocol

import numpy as np

from gem_occ_ros.errors import GemOccError
from gem_occ_ros.types import Observation, QueryResult

__all__ = ["INSTALL_HINT", "FrameMapper", "PeerUnavailableError", "camera_points", "make_peer", "peer_status"]

INSTALL_HINT = "install the bench extra: make bench-deps (or pip install -r requirements-bench.txt)"

_MODULES = {
    "octomap": ("gem_occ_ros.eval.peers.octomap", "OctoMapPeer", "pyoctomap"),
    "open3d_tsdf": ("gem_occ_ros.eval.peers.open3d_tsdf", "Open3DTSDFPeer", "open3d"),
}


class PeerUnavailableError(GemOccError):
    """A peer's library is not installed (or cannot load); the message says what to install."""


class FrameMapper(Protocol):
    """A mapper a benchmark drives: posed frames in, point queries out."""

    name: str

    def integrate(self, views: Sequence[Observation]) -> None:
        """Fuse one viewpoint (one observation, or the sub-cameras of a panorama)."""
        ...

    def query(self, points: np.ndarray) -> QueryResult:
        """State and label at (N, 3) world points."""
        ...

    def memory_bytes(self) -> int:
        """Bytes the map holds."""
        ...


def camera_points(
    obs: Observation, *, stride: int, max_range: float, min_range: float = 0.05
) -> tuple[np.ndarray, np.ndarray]:
    """World points of the valid depth pixels at ``stride`` and their labels (0 where the frame has none)."""
    if obs.depth is None:
        return np.zeros((0, 3)), np.zeros(0, dtype=np.uint8)
    d = np.asarray(obs.depth, dtype=np.float64)[::stride, ::stride]
    v, u = np.mgrid[0 : obs.depth.shape[0] : stride, 0 : obs.depth.shape[1] : stride]
    ok = np.isfinite(d) & (d >= min_range) & (d <= max_range)
    z = d[ok]
    K = np.asarray(obs.K, dtype=np.float64)
    T = np.asarray(obs.T_world_cam, dtype=np.float64)
    pc = np.stack([(u[ok] - K[0, 2]) / K[0, 0] * z, (v[ok] - K[1, 2]) / K[1, 1] * z, z], axis=1)
    labels = (
        np.asarray(obs.semantic)[::stride, ::stride][ok].astype(np.uint8)
        if obs.semantic is not None
        else np.zeros(len(z), dtype=np.uint8)
    )
    return pc @ T[:3, :3].T + T[:3, 3], labels


def peer_status(name: str) -> str | None:
    """None when peer ``name`` can run here, else the reason it cannot (with the install command)."""
    try:
        _module, _cls, lib = _MODULES[name]
    except KeyError as exc:
        raise GemOccError(f"unknown peer {name!r}; peers: {sorted(_MODULES)}") from exc
    try:
        importlib.import_module(lib)
    except (ImportError, OSError) as exc:
        return f"{name}: {lib} cannot be imported ({exc}); {INSTALL_HINT}"
    return None


def make_peer(name: str, *, resolution: float = 0.05, max_range: float = 5.0, pixel_stride: int = 1) -> FrameMapper:
    """A fresh peer ``octomap`` or ``open3d_tsdf``.

    Raises:
        PeerUnavailableError: its library is missing.
    """
    reason = peer_status(name)
    if reason is not None:
        raise PeerUnavailableError(reason)
    module, cls, _lib = _MODULES[name]
    factory = getattr(importlib.import_module(module), cls)
    peer: FrameMapper = factory(resolution=resolution, max_range=max_range, pixel_stride=pixel_stride)
    return peer
