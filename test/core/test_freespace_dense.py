"""Dense free space (projective carving): no holes in what the sensor saw through, nothing FREE behind a
surface or outside the room, transient objects cleared, the same map from the same frames."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from gem_occ_ros.bench.room import Frame, evidence_from_frame
from gem_occ_ros.core.config import CoreConfig
from gem_occ_ros.core.freespace import FreeSpaceCache
from gem_occ_ros.data.box_room import Box, Scene, intrinsics, look_at
from gem_occ_ros.labels import STATE_FREE, STATE_OCCUPIED, STATE_UNKNOWN
from gem_occ_ros.mapper import Mapper

from .core_flat import FLAT

W, H = 160, 120
ROOM = Scene(np.zeros(3), np.array([5.0, 4.0, 2.8]))


def _frame(scene: Scene, eye, target, stamp=0.0) -> Frame:
    K = intrinsics(W, H)
    T = look_at(np.asarray(eye, float), np.asarray(target, float))
    depth, labels = scene.render(K, T, W, H)
    return Frame(K, T, depth, labels, stamp)


def _ray_points(f: Frame, rng: np.random.Generator, *, near: float, clearance: float, n: int) -> np.ndarray:
    """Random points on the pixel rays of ``f``, from ``near`` to ``clearance`` before the hit (z-depth), at
    least a free sub-cell (2.5 cm) inside the frustum's sides."""
    u = rng.uniform(-0.5, W - 0.5, n)
    v = rng.uniform(-0.5, H - 0.5, n)
    d = f.depth[np.floor(v + 0.5).astype(int), np.floor(u + 0.5).astype(int)].astype(float)
    z = near + rng.uniform(0, 1, n) * (d - clearance - near)
    margin = 0.025 * f.K[0, 0] / z
    keep = (u > margin - 0.5) & (u < W - 0.5 - margin) & (v > margin - 0.5) & (v < H - 0.5 - margin)
    u, v, z = u[keep], v[keep], z[keep]
    pc = np.stack([(u - f.K[0, 2]) / f.K[0, 0] * z, (v - f.K[1, 2]) / f.K[1, 1] * z, z], axis=1)
    return pc @ f.T[:3, :3].T + f.T[:3, 3]


def test_room_seen_from_4m_has_no_unknown_holes():
    # One frame from the x = 0.5 end towards the far wall 4 m away: every point on a pixel ray, the carve
    # margin (2 sigma of the noise model) plus a sub-cell before its hit and as far from every wall, floor and
    # ceiling, is FREE.
    f = _frame(ROOM, [0.5, 2.0, 1.4], [4.5, 2.0, 1.2])
    assert f.depth.max() > 4.0
    m = Mapper(FLAT())
    m.integrate_evidence([evidence_from_frame(f)])
    cfg = m.config.mapper
    sigma = cfg.noise_a + cfg.noise_b * 4.5**2
    gap = cfg.free_carve_margin * sigma + 0.03
    pts = _ray_points(f, np.random.default_rng(0), near=0.1, clearance=gap, n=60000)
    pts = pts[np.all((pts > ROOM.lo + gap) & (pts < ROOM.hi - gap), axis=1)]
    assert len(pts) > 20000
    state = m.query(pts).state
    assert (state == STATE_FREE).all(), f"{int((state == STATE_UNKNOWN).sum())} UNKNOWN of {len(pts)}"


def test_cells_beside_a_wall_seen_on_precise_depth_are_free():
    # Exact depth of the far wall (x = 5) seen head-on from 2 m: the 5 cm cells whose face lies on the wall
    # are FREE (the carve margin is 2 sigma of the noise, 2 cm, not 3 times the Gaussians' 1.5 cm support
    # bound, and the wall's Gaussians, centred on that face, belong to the cell behind it); the cells the wall
    # passes through are OCCUPIED.
    frames = [_frame(ROOM, [3.0, y, 1.4], [5.0, y, 1.4], stamp=i) for i, y in enumerate((1.8, 2.0, 2.2))]
    m = Mapper(FLAT())
    for f in frames:
        m.integrate_evidence([evidence_from_frame(f)])
    lo, hi = np.array([4.9, 1.6, 1.0]), np.array([5.05, 2.4, 1.8])
    shape, r = m.query_box(lo, hi, 0.05)
    state = r.state.reshape(shape)
    # x cells 4.90-4.95, 4.95-5.00 (beside the wall), 5.00-5.05 (the wall's solid-side cell).
    assert (state[:2] == STATE_FREE).all()
    assert (state[2] == STATE_OCCUPIED).all()


def test_dense_box_behind_wall_and_outside_room_is_never_free():
    # A partition at x 2.5..2.6 across the room but for a 1 m gap at y 3..4; the cameras look at it from x 1.
    scene = Scene(ROOM.lo, ROOM.hi, [Box((2.5, 0.0, 0.0), (2.6, 3.0, 2.8), 3)])
    m = Mapper(FLAT())
    frames = [_frame(scene, [1.0, y, 1.2], [2.5, 1.5, 0.8], stamp=i) for i, y in enumerate(np.linspace(0.6, 2.4, 5))]
    for f in frames:
        m.integrate_evidence([evidence_from_frame(f)])
    # What the cameras saw through, 15 cm clear of every surface: FREE.
    rng = np.random.default_rng(1)
    seen = np.vstack([_ray_points(f, rng, near=0.1, clearance=0.15, n=4000) for f in frames])
    seen = seen[np.all((seen > ROOM.lo + 0.15) & (seen < ROOM.hi - 0.15), axis=1) & (seen[:, 0] < 2.35)]
    assert (m.query(seen).state == STATE_FREE).all()
    lo, hi = np.array([-0.6, -0.6, -0.6]), np.array([5.6, 4.6, 3.4])
    shape, r = m.query_box(lo, hi, 0.05)
    c = lo + (np.stack(np.unravel_index(np.arange(r.state.size), shape), axis=1) + 0.5) * 0.05
    free = r.state == STATE_FREE
    # Behind the partition (5 cm and more), where no ray went through the gap: never FREE.
    behind = np.all((c > [2.65, 0.0, 0.0]) & (c < [5.0, 2.4, 2.8]), axis=1)
    assert behind.sum() > 10000 and not free[behind].any()
    # Beyond the room's walls, floor and ceiling (5 cm and more): never FREE.
    out = np.maximum(ROOM.lo - c, c - ROOM.hi).max(axis=1) > 0.05
    assert not free[out].any()


def test_transient_object_is_cleared_by_later_free_evidence():
    # A box stands in the middle of the room, then is carried away; later frames see the floor behind it.
    spot = np.array([2.5, 2.0, 0.5])
    with_box = Scene(ROOM.lo, ROOM.hi, [Box((2.3, 1.8, 0.0), (2.7, 2.2, 1.0), 10)])
    m = Mapper(FLAT())
    for i in range(3):
        m.integrate_evidence([evidence_from_frame(_frame(with_box, [0.6, 1.6 + 0.4 * i, 1.3], spot, stamp=i))])
    face = np.array([[2.3, y, z] for y in np.linspace(1.9, 2.1, 3) for z in np.linspace(0.3, 0.7, 3)])
    assert (m.query(face).state == STATE_OCCUPIED).all()
    for i in range(8):
        a = -0.6 + 0.15 * i
        eye = spot + 1.8 * np.array([-np.cos(a), np.sin(a), 0.45])
        m.integrate_evidence([evidence_from_frame(_frame(ROOM, eye, spot, stamp=10.0 + i))])
    m.maintain()
    inside = np.array([[x, y, z] for x in (2.35, 2.5, 2.65) for y in (1.85, 2.0, 2.15) for z in (0.3, 0.5, 0.7)])
    assert (m.query(np.vstack([face, inside])).state == STATE_FREE).all()


def _free_arrays(frames: list[Frame], threads: int) -> dict[str, np.ndarray]:
    prev = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        cache = FreeSpaceCache(0.1)
        for f in frames:
            cache.integrate(evidence_from_frame(f), CoreConfig())
        return cache.arrays()
    finally:
        numba.set_num_threads(prev)


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs 2 numba threads")
def test_free_cache_is_the_same_whatever_the_threads():
    frames = [_frame(ROOM, [0.8 + 0.5 * i, 1.0 + 0.3 * i, 1.3], [4.0, 2.5 - 0.2 * i, 0.9]) for i in range(4)]
    one, two, again = _free_arrays(frames, 1), _free_arrays(frames, 2), _free_arrays(frames, 2)
    for k in one:
        assert one[k].tobytes() == two[k].tobytes() == again[k].tobytes(), k
