"""Analytic box rooms with exact depth: the synthetic scenes of the benches, the test feed and the kernel warm-up.

A :class:`Scene` is an axis-aligned room seen from inside (ceiling 1, floor 2, walls 3) holding solid
axis-aligned boxes with labels. Rays are cast with the slab method (numpy), so depth, labels and the occupied
surface are known exactly. :class:`BoxRoom` is the small furnished room of the node tests and
``gem-occ bench node``: a scene plus its camera path, colours and ground truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gem_occ_ros.labels import (
    CEILING,
    FLOOR,
    FURNITURE,
    STATE_FREE,
    STATE_OCCUPIED,
    STATE_UNKNOWN,
    WALL,
    label_colors,
)
from gem_occ_ros.types import Observation

__all__ = [
    "Box",
    "BoxRoom",
    "Scene",
    "intrinsics",
    "look_along",
    "look_at",
    "pinhole_directions",
]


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

    def cast(self, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """First hits of the rays ``o + t d`` (``d`` (..., 3)).

        Returns:
            (t float64, labels uint8, axis): the ray parameter of the hit (the z-depth when ``d`` has z = 1 in
            the camera), its label, and the axis of the room face the ray leaves through (-1 where a box is hit
            first). From outside the room, the ray's exit through the room's far side.
        """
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
            axis = np.where(hit, -1, axis)
        return depth, labels, axis

    def render(self, K: np.ndarray, T: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
        """Exact (H, W) float32 z-depth and uint8 labels of a pinhole camera at pose T (OpenCV optical frame)."""
        d = pinhole_directions(K, width, height) @ T[:3, :3].T  # world direction scaled so that t is the z-depth
        depth, labels, _ = self.cast(T[:3, 3], d)
        return depth.astype(np.float32), labels

    def bbox(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the interior's (lo, hi) corners."""
        return self.lo.copy(), self.hi.copy()

    def transformed(self, T: np.ndarray) -> Scene:
        """The scene moved by a rigid T whose rotation permutes axes (e.g. 90 degrees about z): boxes stay boxes."""
        R, t = T[:3, :3], T[:3, 3]
        if not np.allclose(np.abs(R).sum(axis=0), 1.0) or not np.allclose(np.abs(R), np.round(np.abs(R))):
            raise ValueError("Scene.transformed: the rotation must map axes to axes")

        def move(lo: tuple[float, ...] | np.ndarray, hi: tuple[float, ...] | np.ndarray) -> tuple[np.ndarray, ...]:
            a, b = R @ np.asarray(lo, float) + t, R @ np.asarray(hi, float) + t
            return np.minimum(a, b), np.maximum(a, b)

        lo, hi = move(self.lo, self.hi)
        boxes = [Box(_xyz(move(b.lo, b.hi)[0]), _xyz(move(b.lo, b.hi)[1]), b.label) for b in self.boxes]
        return Scene(lo, hi, boxes)


def _xyz(v: np.ndarray) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def pinhole_directions(K: np.ndarray, width: int, height: int) -> np.ndarray:
    """(H, W, 3) float64 ray directions of the pixels in the camera frame, scaled to z = 1."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    return np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)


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


def look_along(position: np.ndarray, yaw: float, pitch_down: float = 0.25) -> np.ndarray:
    """T_world_cam of an optical frame (x right, y down, z forward) looking along ``yaw``, tilted down."""
    cp, sp = math.cos(pitch_down), math.sin(pitch_down)
    z = np.array([cp * math.cos(yaw), cp * math.sin(yaw), -sp])
    x = np.array([math.sin(yaw), -math.cos(yaw), 0.0])
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, position
    return T


@dataclass
class BoxRoom:
    """A room [0, size] with one furniture block, a circling camera, shaded class colours and ground truth.

    Attributes:
        size: Room extent (m) along x, y, z.
        block_min / block_max: Corners of the furniture block.
        width / height: Image size (px); the camera has a 60 deg horizontal field of view.
    """

    size: tuple[float, float, float] = (5.0, 4.0, 2.6)
    block_min: tuple[float, float, float] = (3.4, 0.6, 0.0)
    block_max: tuple[float, float, float] = (4.4, 1.6, 0.8)
    width: int = 320
    height: int = 240

    @property
    def K(self) -> np.ndarray:
        """Intrinsics of the camera."""
        return intrinsics(self.width, self.height, hfov_deg=60.0)

    @property
    def scene(self) -> Scene:
        """The room as a :class:`Scene`."""
        return Scene(np.zeros(3), np.array(self.size), [Box(self.block_min, self.block_max, FURNITURE)])

    def pose(self, i: int, n: int) -> np.ndarray:
        """Camera ``i`` of ``n`` on a small circle around the room centre, turning a full circle."""
        a = 2 * math.pi * i / max(n, 1)
        c = np.array(self.size) / 2
        pos = np.array([c[0] - 0.6 + 0.3 * math.cos(a), c[1] + 0.3 * math.sin(a), 1.3])
        return look_along(pos, a)

    def render(self, T: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rgb (H, W, 3) uint8, depth (H, W) float32 m, labels (H, W) uint8) seen from T_world_cam."""
        depth, labels = self.scene.render(self.K, T, self.width, self.height)
        u, v = np.meshgrid(np.arange(self.width), np.arange(self.height))
        shade = (0.75 + 0.25 * np.sin(0.05 * u + 0.07 * v))[..., None]
        rgb = np.clip(label_colors(labels) * shade, 0, 255).astype(np.uint8)
        return rgb, depth, labels

    def observation(self, i: int, n: int, *, stamp: float | None = None) -> Observation:
        """Frame ``i`` of ``n`` as an Observation (stamp ``i / 15`` s unless given)."""
        T = self.pose(i, n)
        rgb, depth, labels = self.render(T)
        t = i / 15.0 if stamp is None else stamp
        return Observation(stamp=t, rgb=rgb, K=self.K, T_world_cam=T, depth=depth, semantic=labels)

    def seen_surface(self, i: int, n: int, *, stride: int = 12) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Probe points of frame ``i`` of ``n``: every ``stride``-th pixel's surface point (world frame, from the
        exact depth), its label, and the point half-way along the same ray (seen free)."""
        obs = self.observation(i, n)
        T, K = obs.T_world_cam, self.K
        v, u = np.mgrid[4 : self.height : stride, 4 : self.width : stride]
        z = np.asarray(obs.depth)[v, u]
        pc = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], -1).reshape(-1, 3)
        surface = pc @ T[:3, :3].T + T[:3, 3]
        labels = np.asarray(obs.semantic)[v, u].ravel()
        return surface, labels, T[:3, 3] + 0.5 * (surface - T[:3, 3])

    def ground_truth(self, points: np.ndarray, *, margin: float = 0.06) -> tuple[np.ndarray, np.ndarray]:
        """Expected (state, label) at points: OCCUPIED within ``margin`` of a surface, FREE inside, else UNKNOWN.

        Only meaningful for points the camera saw; callers pick such points.
        """
        p = np.asarray(points, float)
        hi = np.array(self.size)
        bmin, bmax = np.array(self.block_min), np.array(self.block_max)
        inside = np.all((p > margin) & (p < hi - margin), axis=1)
        d_wall = np.minimum(p, hi - p)
        near = np.all((p > -margin) & (p < hi + margin), axis=1) & (d_wall.min(axis=1) < margin)
        in_block = np.all((p > bmin - margin) & (p < bmax + margin), axis=1)
        state = np.full(len(p), STATE_UNKNOWN, np.uint8)
        state[inside] = STATE_FREE
        state[near | in_block] = STATE_OCCUPIED
        label = np.zeros(len(p), np.uint8)
        axis = np.argmin(d_wall, axis=1)
        wall_label = np.where(axis < 2, WALL, np.where(p[:, 2] > hi[2] / 2, CEILING, FLOOR))
        label[near] = wall_label[near]
        label[in_block] = FURNITURE
        return state, label
