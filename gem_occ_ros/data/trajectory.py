"""Collision-free camera trajectories through a procedural scene that leave rooms and come back.

Per storey, a 2D walkable grid (floor support under the cell, nothing between knee and head height,
a clearance radius) is planned on with Dijkstra; a tour visits waypoints room by room, takes the stairs
between storeys, and revisits rooms seen earlier (revisit consistency needs it).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import ndimage, sparse
from scipy.sparse import csgraph

from gem_occ_ros.data.render import cube_face_rotations
from gem_occ_ros.data.scene import Room, Scene
from gem_occ_ros.labels import FLOOR

__all__ = ["WalkGrid", "look_rotation", "pano_viewpoints", "plan_tour", "trajectory"]

_RES = 0.05
_CLEARANCE = 0.32


def look_rotation(yaw: float, pitch_down: float = 0.0) -> np.ndarray:
    """World-from-camera rotation (OpenCV axes) looking along ``yaw`` (rad, from +x) tilted down by ``pitch_down``."""
    R = cube_face_rotations(yaw)["front"]
    a = -pitch_down
    Rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    return R @ Rx


@dataclass
class WalkGrid:
    """Walkable cells of one storey.

    Attributes:
        origin: (2,) xy of cell (0, 0)'s corner.
        z: Floor height of the storey.
        free: (nx, ny) bool walkable (with clearance).
        clearance: (nx, ny) float distance (m) to the nearest blocked cell.
    """

    origin: np.ndarray
    z: float
    free: np.ndarray
    clearance: np.ndarray

    def cell(self, xy: npt.ArrayLike) -> tuple[int, int]:
        ij = np.floor((np.asarray(xy) - self.origin) / _RES).astype(int)
        return int(ij[0]), int(ij[1])

    def xy(self, ij: npt.ArrayLike) -> np.ndarray:
        return self.origin + (np.asarray(ij, dtype=float) + 0.5) * _RES

    def is_free(self, xy: np.ndarray) -> np.ndarray:
        ij = np.floor((np.atleast_2d(xy) - self.origin) / _RES).astype(int)
        ok = np.all((ij >= 0) & (ij < self.free.shape), axis=1)
        out = np.zeros(len(ij), dtype=bool)
        out[ok] = self.free[ij[ok, 0], ij[ok, 1]]
        return out


def _walk_grid(scene: Scene, z: float) -> WalkGrid:
    lo, hi = scene.bounds(margin=0.2)
    origin = lo[:2]
    n = np.ceil((hi[:2] - lo[:2]) / _RES).astype(int)
    support = np.zeros(n, dtype=bool)
    blocked = np.zeros(n, dtype=bool)

    def span(blo: Sequence[float], bhi: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        a = np.clip(np.floor((np.asarray(blo[:2]) - origin) / _RES).astype(int), 0, n)
        b = np.clip(np.ceil((np.asarray(bhi[:2]) - origin) / _RES).astype(int), 0, n)
        return a, b

    for bx in scene.boxes:
        a, b = span(bx.lo, bx.hi)
        if bx.label == FLOOR and abs(bx.hi[2] - z) < 0.05:
            support[a[0] : b[0], a[1] : b[1]] = True
    for bx in scene.boxes:
        # Anything between knee and head height blocks; the floor the camera stands on does not.
        if bx.hi[2] > z + 0.15 and bx.lo[2] < z + 1.95:
            a, b = span(bx.lo, bx.hi)
            blocked[a[0] : b[0], a[1] : b[1]] = True
    walk = support & ~blocked
    clearance = ndimage.distance_transform_edt(walk) * _RES
    return WalkGrid(origin, z, clearance >= _CLEARANCE, clearance)


def _graph(g: WalkGrid) -> tuple[sparse.csr_matrix, np.ndarray]:
    nx, ny = g.free.shape
    ids = -np.ones((nx, ny), dtype=np.int64)
    cells = np.argwhere(g.free)
    ids[cells[:, 0], cells[:, 1]] = np.arange(len(cells))
    rows, cols, w = [], [], []
    # Cost grows near obstacles so paths keep to the middle of rooms and doors.
    cost = 1.0 + 0.6 / np.maximum(g.clearance, 0.05)
    for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
        a = cells
        b = cells + np.array([di, dj])
        ok = (b[:, 0] >= 0) & (b[:, 0] < nx) & (b[:, 1] >= 0) & (b[:, 1] < ny)
        a, b = a[ok], b[ok]
        ok = g.free[b[:, 0], b[:, 1]]
        a, b = a[ok], b[ok]
        step = np.hypot(di, dj) * _RES
        c = step * 0.5 * (cost[a[:, 0], a[:, 1]] + cost[b[:, 0], b[:, 1]])
        rows.append(ids[a[:, 0], a[:, 1]])
        cols.append(ids[b[:, 0], b[:, 1]])
        w.append(c)
    r, c, ww = np.concatenate(rows), np.concatenate(cols), np.concatenate(w)
    m = sparse.csr_matrix((ww, (r, c)), shape=(len(cells), len(cells)))
    return m + m.T, cells


class _Planner:
    def __init__(self, scene: Scene, z: float) -> None:
        self.grid = _walk_grid(scene, z)
        graph, cells = _graph(self.grid)
        # Pockets behind furniture are unreachable: keep the largest connected walkable region.
        _, comp = csgraph.connected_components(graph, directed=False)
        keep = comp == np.argmax(np.bincount(comp))
        self.grid.free[:] = False
        self.grid.free[cells[keep, 0], cells[keep, 1]] = True
        self.graph, self.cells = _graph(self.grid)
        self.index = -np.ones(self.grid.free.shape, dtype=np.int64)
        self.index[self.cells[:, 0], self.cells[:, 1]] = np.arange(len(self.cells))

    def snap(self, xy: npt.ArrayLike) -> int:
        """Id of the free cell nearest to xy."""
        d = np.hypot(*(self.grid.xy(self.cells) - np.asarray(xy)).T)
        return int(np.argmin(d))

    def path(self, a_xy: npt.ArrayLike, b_xy: npt.ArrayLike) -> np.ndarray:
        a, b = self.snap(a_xy), self.snap(b_xy)
        _, pred = csgraph.dijkstra(self.graph, indices=a, return_predecessors=True)
        if pred[b] < 0 and a != b:
            raise RuntimeError("no walkable path between waypoints")
        seq = [b]
        while seq[-1] != a:
            seq.append(int(pred[seq[-1]]))
        return self.grid.xy(self.cells[seq[::-1]])


def _room_waypoints(p: _Planner, room: Room, rng: np.random.Generator, k: int) -> list[np.ndarray]:
    """Up to k well-separated free points inside the room, ordered around its centre."""
    xy = p.grid.xy(p.cells)
    inside = np.all((xy >= np.asarray(room.lo[:2]) + 0.2) & (xy <= np.asarray(room.hi[:2]) - 0.2), axis=1)
    cand = np.flatnonzero(inside)
    if len(cand) == 0:
        return []
    clear = p.grid.clearance[p.cells[cand, 0], p.cells[cand, 1]]
    cand = cand[clear >= np.quantile(clear, 0.3)]
    chosen: list[int] = []
    for _ in range(k):
        pts = xy[cand]
        if chosen:
            dmin = np.min(np.linalg.norm(pts[:, None] - xy[chosen][None], axis=2), axis=1)
        else:
            dmin = np.full(len(cand), 1.0) + rng.random(len(cand)) * 0.01
        if dmin.max() < 0.8:
            break
        chosen.append(int(cand[np.argmax(dmin + rng.random(len(cand)) * 0.3)]))
    c = np.asarray(room.lo[:2]) + np.asarray(room.hi[:2])
    ang = [np.arctan2(*(xy[i] - c / 2)[::-1]) for i in chosen]
    return [xy[chosen[i]] for i in np.argsort(ang)]


def _ground(scene: Scene, xy: np.ndarray, z_prev: float) -> float:
    """Height of the highest floor surface under xy that is at most a step above z_prev."""
    best = -np.inf
    for bx in scene.boxes:
        if bx.label != FLOOR:
            continue
        if bx.lo[0] <= xy[0] <= bx.hi[0] and bx.lo[1] <= xy[1] <= bx.hi[1] and bx.hi[2] <= z_prev + 0.3:
            best = max(best, bx.hi[2])
    return float(best if np.isfinite(best) else z_prev)


def _stair_polyline(scene: Scene, up: bool) -> np.ndarray:
    """The walking line through the U-shaped stairwell (3D, ground level), bottom to top or reverse."""
    from gem_occ_ros.data.layout import FLIGHT, LANDING, RUN, STEPS
    from gem_occ_ros.data.scene_builder import WALL

    s = next(r for r in scene.rooms if r.kind == "stairwell")
    x0, y0 = s.lo[0], s.lo[1]
    ys = y0 + FLIGHT / 2
    yn = y0 + FLIGHT + WALL + FLIGHT / 2
    x_a = x0 + LANDING
    xm = x_a + STEPS * RUN
    corners = [
        (x0 - 0.3, ys),
        (x0 + 0.6, ys),
        (xm + 0.6, ys),
        (xm + 0.6, yn),
        (x0 + 0.6, yn),
        (x0 + 0.6, ys),
        (x0 - 0.3, ys),
    ]
    pts = []
    for a, b in itertools.pairwise(corners):
        n = max(2, int(np.hypot(b[0] - a[0], b[1] - a[1]) / 0.05))
        for t in np.linspace(0, 1, n, endpoint=False):
            pts.append((a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t))
    pts.append(corners[-1])
    z = s.lo[2]
    out = []
    for xy in pts:
        z = _ground(scene, np.asarray(xy), z)
        out.append((xy[0], xy[1], z))
    line = np.asarray(out)
    return line if up else line[::-1]


def plan_tour(scene: Scene, seed: int) -> np.ndarray:
    """A ground-level (N, 3) polyline through the scene with revisits (points ~5 cm apart)."""
    rng = np.random.default_rng([seed, 7])
    storeys = sorted({r.lo[2] for r in scene.rooms if r.kind != "stairwell"})
    planners = {z: _Planner(scene, z) for z in storeys}
    legs: list[np.ndarray] = []

    def walk(z: float, pts: list[np.ndarray], start: np.ndarray | None) -> np.ndarray | None:
        p = planners[z]
        cur = start
        for q in pts:
            if cur is not None:
                seg = p.path(cur, q)
                legs.append(np.column_stack([seg, np.full(len(seg), z)]))
            cur = q
        return cur

    def rooms_on(z: float) -> list[Room]:
        return [r for r in scene.rooms if r.kind != "stairwell" and abs(r.lo[2] - z) < 1e-6]

    cur = None
    first_rooms: list[list[np.ndarray]] = []
    for f, z in enumerate(storeys):
        rooms = rooms_on(z)
        corridor = [r for r in rooms if r.kind == "corridor"]
        others = [r for r in rooms if r.kind != "corridor"]
        order = others if scene.kind == "room" else [others[i] for i in rng.permutation(len(others))]
        for r in order:
            wps = _room_waypoints(planners[z], r, rng, 4 if r.kind == "room" else 2)
            if f == 0:
                first_rooms.append(wps)
            cur = walk(z, wps, cur)
            for c in corridor:
                cw = _room_waypoints(planners[z], c, rng, 2)
                cur = walk(z, cw[:1], cur)
        if f + 1 < len(storeys):
            st = _stair_polyline(scene, up=True)
            cur = walk(z, [st[0, :2]], cur)
            legs.append(st)
            cur = st[-1, :2]
    if len(storeys) > 1:
        st = _stair_polyline(scene, up=False)
        cur = walk(storeys[-1], [st[0, :2]], cur)
        legs.append(st)
        cur = st[-1, :2]
    # Revisit: go back through the first rooms seen.
    for wps in first_rooms[:2]:
        cur = walk(storeys[0], wps[:2], cur)
    if not legs:
        raise RuntimeError("scene has no walkable tour")
    return np.concatenate(legs)


def _smooth(a: np.ndarray, k: int) -> np.ndarray:
    if len(a) < 3 or k < 2:
        return a
    pad = np.pad(a, ((k, k), (0, 0)), mode="edge")
    ker = np.ones(2 * k + 1) / (2 * k + 1)
    return np.column_stack([np.convolve(pad[:, i], ker, mode="valid") for i in range(a.shape[1])])


def _resample(line: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    seg = np.linalg.norm(np.diff(line, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    q = np.linspace(0, s[-1], n)
    pts = np.column_stack([np.interp(q, s, line[:, i]) for i in range(line.shape[1])])
    return pts, q


def trajectory(scene: Scene, frames: int, seed: int, *, eye_height: float | None = None) -> list[np.ndarray]:
    """``frames`` camera-to-world poses (OpenCV optical frame) along a tour of the scene.

    The heading follows the path with a slow yaw sweep (so walls and furniture on both sides are seen)
    and a downward tilt that varies; the eye stays ``eye_height`` above the floor it walks on.
    """
    rng = np.random.default_rng([seed, 8])
    eye = float(rng.uniform(1.35, 1.6)) if eye_height is None else eye_height
    line = plan_tour(scene, seed)
    line = np.concatenate([_smooth(line[:, :2], 6), _smooth(line[:, 2:], 8)], axis=1)
    pts, s = _resample(line, max(frames, 2))
    ahead, _ = _resample(line, max(frames, 2) * 4)
    tangent = np.gradient(_smooth(ahead[:, :2], 20), axis=0)[::4][: len(pts)]
    sweep_amp = float(rng.uniform(0.4, 0.7))
    sweep_len = float(rng.uniform(4.0, 7.0))
    phase = float(rng.uniform(0, 2 * np.pi))
    poses = []
    for i, p in enumerate(pts[:frames]):
        yaw = np.arctan2(tangent[i, 1], tangent[i, 0]) + sweep_amp * np.sin(2 * np.pi * s[i] / sweep_len + phase)
        pitch = np.deg2rad(18 + 8 * np.sin(2 * np.pi * s[i] / (sweep_len * 0.7) + 1.3 * phase))
        T = np.eye(4)
        T[:3, :3] = look_rotation(float(yaw), float(pitch))
        T[:3, 3] = (p[0], p[1], p[2] + eye + 0.02 * np.sin(s[i] * 4.0))
        poses.append(T)
    return poses


def pano_viewpoints(scene: Scene, count: int, seed: int, *, spacing: float = 1.2) -> list[np.ndarray]:
    """Level panorama poses (rotation = the ``front`` face at a random yaw) along the tour.

    Viewpoints are ``spacing`` metres apart along the path, or evenly spread when ``count`` needs more room.
    """
    rng = np.random.default_rng([seed, 9])
    line = plan_tour(scene, seed)
    seg = np.linalg.norm(np.diff(line, axis=0), axis=1)
    length = float(seg.sum())
    n = max(1, min(count, int(length / spacing) + 1)) if spacing > 0 else count
    pts, _ = _resample(line, max(n, 2))
    pts = pts[:n]
    if n < count:
        # More panoramas than the path holds at this spacing: spread them evenly instead.
        pts, _ = _resample(line, max(count, 2))
        pts = pts[:count]
    eye = float(rng.uniform(1.4, 1.6))
    out = []
    for p in pts:
        T = np.eye(4)
        T[:3, :3] = cube_face_rotations(float(rng.uniform(-np.pi, np.pi)))["front"]
        T[:3, 3] = (p[0], p[1], p[2] + eye)
        out.append(T)
    return out
