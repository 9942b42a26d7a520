"""Surface ground truth and the visibility masks of the target construction, on an evaluation grid.

The scene's semantic voxels come from its surfaces, as the paper's annotation pipeline voxelizes meshes: a
voxel is *occupied* when an exposed face of the scene's solids passes through it (a face inside another solid
or pressed against one is no surface). A face that lies exactly on a voxel face belongs to the voxel on its
solid side, so every surface is one voxel thick. A voxel is *empty* when no solid overlaps it. The interior
of a solid (overlapped, no surface through it) is neither: no sensor can see it.

What a sequence saw comes from its depth images through the target construction's depth-consistency test
(:func:`gem_occ_ros.data.targets.classify_voxels`): a voxel is *observed* when it lies in front of the depth
of some pixel or within the band ``tau`` of it. The evaluation target is then: occupied = surface voxels
observed; free = empty voxels observed (between a camera and its first hit); unknown = the rest, ignored.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numba
import numpy as np

from gem_occ_ros.data.grid import GridSpec, SceneGT
from gem_occ_ros.data.scene import LABEL_PRIORITY, Scene
from gem_occ_ros.data.targets import DepthView, classify_voxels
from gem_occ_ros.errors import DataError
from gem_occ_ros.labels import EMPTY, IGNORE, NUM_CLASSES

__all__ = [
    "EvalScene",
    "EvalTarget",
    "FrameVisibility",
    "build_target",
    "eval_scene",
    "frame_visibility",
    "surface_from_solid",
    "surface_labels",
]

_FACE_SAMPLES = 4
"""Samples per voxel edge on each face: a face crossing a voxel by a quarter of its edge still marks it."""
_EPS = 1e-5
"""Offset (m) off a face that tells its solid side from its open side."""
_MAX_DEPTH = 10.0
"""Depth (m) beyond which a pixel does not widen a frame's sub-grid (the simulator's far plane is nearer)."""


@numba.njit(cache=True)
def _exposed(  # pragma: no cover - compiled
    pts: np.ndarray, out_n: np.ndarray, cand: np.ndarray, lo: np.ndarray, hi: np.ndarray, keep: np.ndarray
) -> None:
    for s in range(pts.shape[0]):
        qx = pts[s, 0] + out_n[0]
        qy = pts[s, 1] + out_n[1]
        qz = pts[s, 2] + out_n[2]
        free = True
        for c in cand:
            if lo[c, 0] < qx < hi[c, 0] and lo[c, 1] < qy < hi[c, 1] and lo[c, 2] < qz < hi[c, 2]:
                free = False
                break
        keep[s] = free


def surface_labels(scene: Scene, grid: GridSpec) -> np.ndarray:
    """Labels of the voxels the scene's exposed surfaces pass through.

    Args:
        scene: The procedural scene (axis-aligned boxes).
        grid: Evaluation grid.

    Returns:
        (nx, ny, nz) uint8: 1..11 on surface voxels (where surfaces of two classes meet, the class painted
        last in :data:`~gem_occ_ros.data.scene.LABEL_PRIORITY` wins), 0 elsewhere.
    """
    lo, hi, lab = scene.box_arrays()
    out = np.zeros(grid.shape, dtype=np.uint8)
    if len(lo) == 0:
        return out
    o, vs, shape = grid.origin_array, grid.voxel_size, np.asarray(grid.shape)
    g_lo, g_hi = o, o + grid.extent
    rank = np.array([LABEL_PRIORITY.index(int(c)) for c in lab])
    flat_parts: list[np.ndarray] = []
    rank_parts: list[np.ndarray] = []
    label_parts: list[np.ndarray] = []
    for b in range(len(lo)):
        for axis in range(3):
            u, v = [a for a in range(3) if a != axis]
            f_lo = np.maximum(lo[b], g_lo)
            f_hi = np.minimum(hi[b], g_hi)
            if f_hi[u] <= f_lo[u] or f_hi[v] <= f_lo[v]:
                continue
            for side in (0, 1):
                c = hi[b, axis] if side else lo[b, axis]
                if not g_lo[axis] <= c <= g_hi[axis]:
                    continue
                sign = 1.0 if side else -1.0
                step = vs / _FACE_SAMPLES
                nu = max(1, int(np.ceil((f_hi[u] - f_lo[u]) / step)))
                nv = max(1, int(np.ceil((f_hi[v] - f_lo[v]) / step)))
                su = f_lo[u] + (np.arange(nu) + 0.5) * (f_hi[u] - f_lo[u]) / nu
                sv = f_lo[v] + (np.arange(nv) + 0.5) * (f_hi[v] - f_lo[v]) / nv
                pts = np.empty((nu * nv, 3))
                pts[:, axis] = c
                pts[:, u] = np.repeat(su, nv)
                pts[:, v] = np.tile(sv, nu)
                # Boxes that can cover the face from its open side.
                near = np.all(lo <= np.maximum(f_hi, c + _EPS), axis=1) & np.all(
                    hi >= np.minimum(f_lo, c - _EPS), axis=1
                )
                near[b] = False
                keep = np.ones(len(pts), dtype=np.bool_)
                n = np.zeros(3)
                n[axis] = sign * _EPS
                _exposed(pts, n, np.flatnonzero(near).astype(np.int64), lo, hi, keep)
                pts = pts[keep]
                if not len(pts):
                    continue
                pts[:, axis] -= sign * _EPS  # the voxel on the solid side
                idx = np.floor((pts - o) / vs).astype(np.int64)
                ok = np.all((idx >= 0) & (idx < shape), axis=1)
                idx = idx[ok]
                flat = np.unique((idx[:, 0] * shape[1] + idx[:, 1]) * shape[2] + idx[:, 2])
                flat_parts.append(flat)
                rank_parts.append(np.full(len(flat), rank[b]))
                label_parts.append(np.full(len(flat), lab[b], dtype=np.uint8))
    if not flat_parts:
        return out
    flat = np.concatenate(flat_parts)
    ranks = np.concatenate(rank_parts)
    labels = np.concatenate(label_parts)
    order = np.argsort(ranks, kind="stable")  # higher priority written last wins
    out.reshape(-1)[flat[order]] = labels[order]
    return out


def surface_from_solid(labels: np.ndarray) -> np.ndarray:
    """Surface voxels of a solid label grid (stored scene GT without scene geometry).

    A solid voxel (1..11) is a surface voxel when one of its 6 neighbours is empty (0 or 255 outside the
    annotated support is taken as open space only where it is 0).

    Returns:
        (nx, ny, nz) uint8: the solid label on surface voxels, 0 elsewhere.
    """
    lab = np.asarray(labels, dtype=np.uint8)
    solid = (lab >= 1) & (lab <= NUM_CLASSES)
    empty = np.pad(lab == EMPTY, 1, constant_values=False)
    touch = np.zeros(lab.shape, dtype=bool)
    nx, ny, nz = lab.shape
    for axis in range(3):
        for d in (-1, 1):
            sl = [slice(1, nx + 1), slice(1, ny + 1), slice(1, nz + 1)]
            sl[axis] = slice(1 + d, 1 + d + lab.shape[axis])
            touch |= empty[tuple(sl)]
    return np.where(solid & touch, lab, 0).astype(np.uint8)


@dataclass
class EvalScene:
    """The scene side of the ground truth on an evaluation grid (no visibility yet).

    Attributes:
        grid: Evaluation grid.
        surface: (nx, ny, nz) uint8: 1..11 on surface voxels, 0 elsewhere.
        empty: (nx, ny, nz) bool: no solid overlaps the voxel.
        source: ``scene`` (exact, from the scene geometry) or ``scene_gt`` (from a stored solid grid).
    """

    grid: GridSpec
    surface: np.ndarray
    empty: np.ndarray
    source: str


def eval_scene(scene: Scene | None, grid: GridSpec, *, solid: SceneGT | None = None) -> EvalScene:
    """Surface and empty voxels of a scene on ``grid``.

    Args:
        scene: Scene geometry (exact surfaces); None to derive them from ``solid``.
        grid: Evaluation grid.
        solid: Stored solid ground truth on ``grid`` (used when ``scene`` is None).

    Raises:
        DataError: neither is given, or ``solid`` is on another grid.
    """
    if scene is not None:
        lab = scene.voxelize(grid=grid).labels
        return EvalScene(grid, surface_labels(scene, grid), (lab == EMPTY) | (lab == IGNORE), "scene")
    if solid is None:
        raise DataError("surface ground truth needs the scene geometry or a stored scene ground truth")
    if solid.grid != grid:
        raise DataError(f"stored scene ground truth is on {solid.grid}, not the evaluation grid {grid}")
    return EvalScene(grid, surface_from_solid(solid.labels), solid.labels == EMPTY, "scene_gt")


@dataclass
class FrameVisibility:
    """What one frame's depth saw, on the sub-grid ``[lo, hi)`` of the evaluation grid around its frustum.

    Attributes:
        lo: (3,) first voxel index of the sub-grid.
        hi: (3,) one past its last voxel index.
        observed: Bool mask of the sub-grid: in front of the depth or within ``tau`` of it.
    """

    lo: np.ndarray
    hi: np.ndarray
    observed: np.ndarray

    def slices(self) -> tuple[slice, slice, slice]:
        """Index of the sub-grid in the full grid."""
        return (slice(self.lo[0], self.hi[0]), slice(self.lo[1], self.hi[1]), slice(self.lo[2], self.hi[2]))


def frame_visibility(grid: GridSpec, views: Iterable[DepthView], *, tau: float | None = None) -> FrameVisibility:
    """Voxels of ``grid`` the views of one time step observed (every pixel ray tested through its voxels).

    Args:
        grid: Evaluation grid.
        views: (K, T_world_cam, depth) of each camera of the step.
        tau: Depth-consistency band (m); default that of the target construction.
    """
    views = list(views)
    o, vs, shape = grid.origin_array, grid.voxel_size, np.asarray(grid.shape)
    corners = []
    for K, T, depth in views:
        d = np.asarray(depth, dtype=np.float64)
        v, u = np.nonzero((d > 0) & (d < _MAX_DEPTH))
        if not len(u):
            continue
        z = d[v, u]
        pc = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=1)
        pw = pc @ np.asarray(T)[:3, :3].T + np.asarray(T)[:3, 3]
        corners += [pw.min(0), pw.max(0), np.asarray(T)[:3, 3]]
    if not corners:
        z3 = np.zeros(3, dtype=np.int64)
        return FrameVisibility(z3, z3, np.zeros((0, 0, 0), dtype=bool))
    pts = np.asarray(corners)
    lo = np.clip(np.floor((pts.min(0) - o) / vs).astype(np.int64) - 2, 0, shape)
    hi = np.clip(np.ceil((pts.max(0) - o) / vs).astype(np.int64) + 2, 0, shape)
    if np.any(hi <= lo):
        return FrameVisibility(lo, lo, np.zeros((0, 0, 0), dtype=bool))
    sub = GridSpec.make(o + lo * vs, vs, hi - lo)
    return FrameVisibility(lo, hi, classify_voxels(sub, views, tau=tau) > 0)


@dataclass
class EvalTarget:
    """The evaluation target of a sequence: surface ground truth under what the sequence observed.

    Attributes:
        scene: The scene side (surface, empty).
        first_seen: (nx, ny, nz) int32: index of the first time step that observed the voxel, -1 never.
        steps: Number of time steps the target covers.
    """

    scene: EvalScene
    first_seen: np.ndarray
    steps: int

    @property
    def grid(self) -> GridSpec:
        """Evaluation grid."""
        return self.scene.grid

    def observed(self, until: int | None = None) -> np.ndarray:
        """Voxels observed by time step ``until`` (inclusive; None: the whole sequence)."""
        if until is None:
            return self.first_seen >= 0
        return (self.first_seen >= 0) & (self.first_seen <= until)

    def labels(self, until: int | None = None) -> np.ndarray:
        """Dense target labels: 1..11 observed surface, 0 observed free, 255 unknown (ignored)."""
        seen = self.observed(until)
        out = np.full(self.grid.shape, IGNORE, dtype=np.uint8)
        out[seen & self.scene.empty] = EMPTY
        surf = seen & (self.scene.surface > 0)
        out[surf] = self.scene.surface[surf]
        return out

    def occupied(self, until: int | None = None) -> np.ndarray:
        """Observed surface voxels."""
        return self.observed(until) & (self.scene.surface > 0)

    def free(self, until: int | None = None) -> np.ndarray:
        """Observed empty voxels (between a camera and its first hit)."""
        return self.observed(until) & self.scene.empty

    def valid(self, until: int | None = None) -> np.ndarray:
        """Voxels with a defined target state (occupied or free)."""
        return self.observed(until) & (self.scene.empty | (self.scene.surface > 0))


def build_target(scene: EvalScene, steps: Iterable[Iterable[DepthView]], *, tau: float | None = None) -> EvalTarget:
    """The evaluation target of a sequence: ``scene`` under the visibility of every time step's depth.

    Args:
        scene: Surface and empty voxels on the evaluation grid (:func:`eval_scene`).
        steps: Per time step, the (K, T_world_cam, depth) of its cameras, in sequence order.
        tau: Depth-consistency band (m).
    """
    first = np.full(scene.grid.shape, -1, dtype=np.int32)
    n = 0
    for n, views in enumerate(steps, start=1):
        fv = frame_visibility(scene.grid, views, tau=tau)
        if not fv.observed.size:
            continue
        sub = first[fv.slices()]
        sub[fv.observed & (sub < 0)] = n - 1
    return EvalTarget(scene, first, n)
