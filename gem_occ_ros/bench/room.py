"""The fixed synthetic data of ``gem-occ bench core`` and the core tests: a furnished analytic box room.

The room is a :class:`~gem_occ_ros.data.box_room.Scene` (exact depth and labels); ``surface_voxels``
voxelizes the surface points the frames actually see, so the occupied surface is known analytically.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gem_occ_ros.data.box_room import Box, Scene, intrinsics, look_at
from gem_occ_ros.labels import FURNITURE, TABLE
from gem_occ_ros.predictor.base import labels_to_evidence
from gem_occ_ros.types import LocalEvidence

__all__ = ["Frame", "default_room", "evidence_from_frame", "room_sequence", "surface_voxels"]


def default_room() -> Scene:
    """5 x 4 x 2.8 m room with a table and a cabinet; offset so faces do not sit on 5 cm voxel boundaries."""
    o = np.array([0.012, 0.017, 0.011])

    def at(*xyz: float) -> tuple[float, float, float]:
        v = np.add(o, xyz)
        return (float(v[0]), float(v[1]), float(v[2]))

    return Scene(
        o,
        np.add(o, (5.0, 4.0, 2.8)),
        [Box(at(1.0, 0.8, 0.0), at(1.8, 1.6, 0.75), TABLE), Box(at(3.6, 3.45, 0.0), at(4.8, 3.95, 1.8), FURNITURE)],
    )


@dataclass
class Frame:
    """One rendered frame."""

    K: np.ndarray
    T: np.ndarray
    depth: np.ndarray
    labels: np.ndarray
    stamp: float


def room_sequence(
    scene: Scene | None = None, *, n_frames: int = 30, width: int = 320, height: int = 240, laps: float = 1.0
) -> list[Frame]:
    """Frames of a camera circling the room centre at 1.4 m, looking outwards and slightly down."""
    scene = scene or default_room()
    K = intrinsics(width, height)
    c = 0.5 * (scene.lo + scene.hi)
    frames = []
    for i in range(n_frames):
        a = 2 * np.pi * laps * i / max(n_frames, 1)
        eye = np.array([c[0] + 0.6 * np.cos(a), c[1] + 0.5 * np.sin(a), scene.lo[2] + 1.4])
        target = eye + np.array([np.cos(a + 0.4), np.sin(a + 0.4), -0.35 + 0.25 * np.sin(3 * a)])
        T = look_at(eye, target)
        depth, labels = scene.render(K, T, width, height)
        frames.append(Frame(K, T, depth, labels, float(i) * 0.1))
    return frames


def evidence_from_frame(
    frame: Frame, *, label_confidence: float = 0.9, confidence: float = 1.0, depth: np.ndarray | None = None
) -> LocalEvidence:
    """LocalEvidence of a frame: exact depth (or ``depth``), labels as distributions with ``label_confidence``
    (the oracle predictor's: pixels without a class 1..11 have no label), every pixel at ``confidence``."""
    d = frame.depth if depth is None else depth
    h, w = d.shape
    prob, _ = labels_to_evidence(
        frame.labels,
        (h, w),
        label_confidence=label_confidence,
        labelled_confidence=confidence,
        unlabelled_confidence=confidence,
    )
    return LocalEvidence(
        depth=d.astype(np.float32),
        sem_prob=prob,
        confidence=np.full((h, w), confidence, dtype=np.float32),
        valid=np.isfinite(d) & (d > 0),
        K=frame.K,
        T_world_cam=frame.T,
        stamp=frame.stamp,
    )


def surface_voxels(frames: list[Frame], *, resolution: float = 0.05, max_range: float = 5.0) -> set[tuple[int, ...]]:
    """Indices floor(p / res) of the voxels holding the exact surface points the frames see (within range)."""
    out: set[tuple[int, ...]] = set()
    for f in frames:
        h, w = f.depth.shape
        u, v = np.meshgrid(np.arange(w), np.arange(h))
        ok = (f.depth > 0) & (f.depth <= max_range)
        z = f.depth[ok].astype(np.float64)
        pc = np.stack([(u[ok] - f.K[0, 2]) / f.K[0, 0] * z, (v[ok] - f.K[1, 2]) / f.K[1, 1] * z, z], axis=1)
        pw = pc @ f.T[:3, :3].T + f.T[:3, 3]
        idx = np.unique(np.floor(pw / resolution).astype(np.int64), axis=0)
        out.update(map(tuple, idx.tolist()))
    return out
