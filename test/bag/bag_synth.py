"""Synthetic frames for the bag tests (no simulator needed); imported by tests as ``bag_synth``."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from gem_occ_ros.types import Observation, ObservationGroup


def make_frames(n: int, *, h: int = 24, w: int = 32, seed: int = 0) -> Iterator[Observation]:
    """``n`` posed RGB-D frames of one camera moving along x; depth 2 m, labels 'wall' (3)."""
    rng = np.random.default_rng(seed)
    K = np.array([[30.0, 0.0, w / 2], [0.0, 30.0, h / 2], [0.0, 0.0, 1.0]])
    for i in range(n):
        T = np.eye(4)
        T[0, 3] = 0.1 * i
        depth = np.full((h, w), 2.0, np.float32)
        depth[0, 0] = 0.0
        yield Observation(
            stamp=100.0 + 0.1 * i,
            rgb=rng.integers(0, 255, (h, w, 3), dtype=np.uint8),
            K=K,
            T_world_cam=T,
            depth=depth,
            semantic=np.full((h, w), 3, np.uint8),
        )


def _yaw(a: float) -> np.ndarray:
    T = np.eye(4)
    T[[0, 0, 2, 2], [0, 2, 0, 2]] = np.cos(a), np.sin(a), -np.sin(a), np.cos(a)  # about the optical y axis
    return T


def make_pano(n: int, *, cameras: int = 3, prefix: str = "pano/cam") -> Iterator[ObservationGroup]:
    """``n`` pano groups of ``cameras`` rigidly mounted sub-cameras (yawed by 2*pi/cameras)."""
    for i, o in enumerate(make_frames(n)):
        base = np.asarray(o.T_world_cam)
        yield ObservationGroup(
            [
                Observation(
                    stamp=o.stamp,
                    rgb=o.rgb,
                    K=o.K,
                    T_world_cam=base @ _yaw(2 * np.pi * c / cameras + 0.0 * i),
                    depth=o.depth,
                    camera=f"{prefix}{c}",
                )
                for c in range(cameras)
            ]
        )
