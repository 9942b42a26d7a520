"""Held-out depth agreement (gem_occ_ros.data.depth_consistency) on hand-made maps with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gem_occ_ros.data.depth_consistency import depth_consistency, first_occupied_depth, sample_pixels
from gem_occ_ros.errors import InputError
from gem_occ_ros.labels import STATE_FREE, STATE_OCCUPIED
from gem_occ_ros.types import Observation, QueryResult

K = np.array([[50.0, 0.0, 32.0], [0.0, 50.0, 24.0], [0.0, 0.0, 1.0]])


class SlabMap:
    """OCCUPIED where ``lo <= x <= hi`` (a wall across the world x axis), FREE elsewhere."""

    def __init__(self, lo: float, hi: float) -> None:
        self.lo, self.hi = lo, hi
        self.queried = 0

    def query(self, points: np.ndarray) -> QueryResult:
        self.queried += len(points)
        occ = (points[:, 0] >= self.lo) & (points[:, 0] <= self.hi)
        n = len(points)
        state = np.where(occ, STATE_OCCUPIED, STATE_FREE).astype(np.uint8)
        return QueryResult(state, np.zeros(n, np.uint8), occ.astype(np.float32), np.zeros(n, np.float32))


def _pose_looking_along_x(origin: tuple[float, float, float]) -> np.ndarray:
    """Camera optical z along world +x (x right = world -y, y down = world -z)."""
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    T[:3, 3] = origin
    return T


def _frame(depth_value: float, *, origin: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Observation:
    depth = np.full((48, 64), depth_value, dtype=np.float32)
    depth[:4] = 0.0  # invalid rows are never sampled
    return Observation(
        stamp=0.0,
        rgb=np.zeros((48, 64, 3), np.uint8),
        K=K,
        T_world_cam=_pose_looking_along_x(origin),
        depth=depth,
    )


def test_a_wall_where_the_depth_says_agrees_exactly():
    # Wall 2 m ahead of a camera at x = 0.5: measured depth 2.0, first occupied sample at z = 2.00.
    m = SlabMap(2.495, 2.6)
    r = depth_consistency(m, [_frame(2.0, origin=(0.5, 0.0, 0.0))], rays_per_frame=200, step=0.01, max_depth=4.0)
    assert r.rays == 200 and r.hits == 200 and r.within == 200
    assert r.share_within == 1.0 and r.hit_share == 1.0
    assert r.median_error == pytest.approx(0.0, abs=1e-9)
    assert m.queried == 200 * 400  # 1 cm steps up to 4 m


def test_a_wall_too_near_or_too_far_is_outside_the_tolerance():
    near = depth_consistency(SlabMap(1.9, 1.95), [_frame(2.0)], rays_per_frame=100, tolerance=0.05)
    assert near.hits == 100 and near.within == 0
    assert near.median_error == pytest.approx(0.1, abs=1e-6)
    close = depth_consistency(SlabMap(1.96, 2.2), [_frame(2.0)], rays_per_frame=100, tolerance=0.05)
    assert close.within == 100 and close.median_error == pytest.approx(0.04, abs=1e-6)


def test_rays_that_meet_nothing_count_against_the_share():
    empty = depth_consistency(SlabMap(10.0, 11.0), [_frame(2.0)], rays_per_frame=50)
    assert empty.rays == 50 and empty.hits == 0 and empty.within == 0
    assert empty.share_within == 0.0 and math.isnan(empty.median_error)
    # Depth beyond the marched range is not cast at all.
    far = depth_consistency(SlabMap(2.0, 2.1), [_frame(5.0)], rays_per_frame=50, max_depth=4.0)
    assert far.rays == 0 and far.share_within == 0.0


def test_first_occupied_depth_follows_the_pixel_ray():
    # An off-centre pixel's ray is slanted; the optical z of its hit on a wall at world x = 1 is still 1.
    T = _pose_looking_along_x((0.0, 0.0, 0.0))
    z = first_occupied_depth(SlabMap(0.995, 1.5), K, T, np.array([0, 32, 63]), np.array([0, 24, 47]), step=0.01)
    assert np.allclose(z, 1.0)
    with pytest.raises(InputError):
        first_occupied_depth(SlabMap(0, 1), K, T, np.array([0]), np.array([0]), step=0.0)


def test_sample_pixels_draws_only_valid_distinct_pixels():
    depth = np.zeros((10, 20), np.float32)
    depth[2:5, 3:9] = 1.5
    depth[7, 7] = np.nan
    depth[8, 8] = 9.0
    u, v = sample_pixels(depth, count=10, min_depth=0.1, max_depth=4.0, rng=np.random.default_rng(1))
    assert len(u) == 10 and len(set(zip(u.tolist(), v.tolist(), strict=True))) == 10
    assert np.all(depth[v, u] == 1.5)
    u, v = sample_pixels(depth, count=100, min_depth=0.1, max_depth=4.0, rng=np.random.default_rng(1))
    assert len(u) == 18  # all valid pixels when fewer than asked


def test_a_frame_without_depth_is_refused():
    o = _frame(2.0)
    o.depth = None
    with pytest.raises(InputError, match="needs depth"):
        depth_consistency(SlabMap(0, 1), [o])
