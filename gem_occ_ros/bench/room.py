"""An analytic box room with exact depth: the fixed synthetic data of ``gem-occ bench core`` and the core tests.

The room is an axis-aligned box seen from inside (floor 2, ceiling 1, walls 3) holding solid axis-aligned
boxes with labels. Depth is the exact z-depth of the first ray-box hit (slab method, numpy), so the
occupied surface is known analytically: ``surface_voxels`` voxelizes the points the frames actually see.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gem_occ_ros.labels import NUM_CLASSES
from gem_occ_ros.types import LocalEvidence

__all__ = [
    "Box",
    "Frame",
    "Scene",
    "default_room",
    "evidence_from_frame",
    "intrinsics",
    "look_at",
    "room_sequence",
    "surface_voxels",
]

FLOOR, CEILING, WALL, TABLE, FURNITURE = 2, 1, 3, 8, 10


@dataclass(frozen=True)
class Box:
    """Solid axis-aligned box with a label."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    label: int


@dataclass
class Scene:
    """Room interior [lo, hi] plus solid boxes."""

    lo: np.ndarray
    hi: np.ndarray
    boxes: list[Box] = field(default_factory=list)

    def render(self, K: np.ndarray, T: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
        """Exact (H, W) float32 z-depth and uint8 labels of a pinhole camera at pose T (OpenCV optical frame)."""
        u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
        dc = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
        d = dc @ T[:3, :3].T  # world direction scaled so that t is the z-depth
        o = T[:3, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / d
            t1 = (self.lo - o) * inv
            t2 = (self.hi - o) * inv
        tmax = np.maximum(t1, t2)
        axis = np.argmin(tmax, axis=-1)
        depth = np.take_along_axis(tmax, axis[..., None], -1)[..., 0]
        upper = np.take_along_axis(t2 >= t1, axis[..., None], -1)[..., 0]
        labels = np.full(depth.shape, WALL, dtype=np.uint8)
        labels[(axis == 2) & ~upper] = FLOOR
        labels[(axis == 2) & upper] = CEILING
        for b in self.boxes:
            with np.errstate(divide="ignore", invalid="ignore"):
                a1 = (np.asarray(b.lo) - o) * inv
                a2 = (np.asarray(b.hi) - o) * inv
            tn = np.minimum(a1, a2).max(axis=-1)
            tf = np.maximum(a1, a2).min(axis=-1)
            hit = (tn <= tf) & (tn > 1e-6) & (tn < depth)
            depth = np.where(hit, tn, depth)
            labels[hit] = b.label
        return depth.astype(np.float32), labels

    def bbox(self) -> tuple[np.ndarray, np.ndarray]:
        return self.lo.copy(), self.hi.copy()

    def transformed(self, T: np.ndarray) -> Scene:
        """The scene moved by a rigid T whose rotation permutes axes (e.g. 90 degrees about z): boxes stay boxes."""
        R, t = T[:3, :3], T[:3, 3]
        if not np.allclose(np.abs(R).sum(axis=0), 1.0) or not np.allclose(np.abs(R), np.round(np.abs(R))):
            raise ValueError("Scene.transformed: the rotation must map axes to axes")

        def move(lo, hi):
            a, b = R @ np.asarray(lo, float) + t, R @ np.asarray(hi, float) + t
            return np.minimum(a, b), np.maximum(a, b)

        lo, hi = move(self.lo, self.hi)
        boxes = [Box(tuple(move(b.lo, b.hi)[0]), tuple(move(b.lo, b.hi)[1]), b.label) for b in self.boxes]
        return Scene(lo, hi, boxes)


def default_room() -> Scene:
    """5 x 4 x 2.8 m room with a table and a cabinet; offset so faces do not sit on 5 cm voxel boundaries."""
    o = np.array([0.012, 0.017, 0.011])

    def at(*xyz: float) -> tuple[float, float, float]:
        return tuple(float(v) for v in np.add(o, xyz))  # type: ignore[return-value]

    return Scene(
        o,
        np.add(o, (5.0, 4.0, 2.8)),
        [Box(at(1.0, 0.8, 0.0), at(1.8, 1.6, 0.75), TABLE), Box(at(3.6, 3.45, 0.0), at(4.8, 3.95, 1.8), FURNITURE)],
    )


def intrinsics(width: int, height: int, *, hfov_deg: float = 70.0) -> np.ndarray:
    """Pinhole K with square pixels and the principal point at the centre."""
    f = 0.5 * width / np.tan(np.radians(hfov_deg) / 2)
    return np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]], dtype=np.float64)


def look_at(eye: np.ndarray, target: np.ndarray, *, up: tuple[float, float, float] = (0, 0, 1)) -> np.ndarray:
    """4x4 camera pose (OpenCV optical frame: z forward, x right, y down) at ``eye`` looking at ``target``."""
    eye = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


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
    """LocalEvidence of a frame: exact depth (or ``depth``), labels as distributions with ``label_confidence``."""
    d = frame.depth if depth is None else depth
    h, w = d.shape
    other = (1.0 - label_confidence) / (NUM_CLASSES - 1)
    prob = np.full((h, w, NUM_CLASSES), other, dtype=np.float32)
    lab = frame.labels.astype(np.intp)
    ok = (lab >= 1) & (lab <= NUM_CLASSES)
    rows, cols = np.nonzero(ok)
    prob[rows, cols, lab[rows, cols] - 1] = label_confidence
    prob[~ok] = 1.0 / NUM_CLASSES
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
