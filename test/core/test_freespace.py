"""Free-space evidence: floaters are removed, occluded geometry is kept, behind the first hit stays UNKNOWN."""

from __future__ import annotations

import numpy as np
import pytest

from gem_occ_ros.bench.room import Frame, evidence_from_frame
from gem_occ_ros.core.config import CoreConfig
from gem_occ_ros.core.freespace import FreeSpaceCache, apply_free_beta, free_space_beta
from gem_occ_ros.core.store import GaussianStore
from gem_occ_ros.data.box_room import Box, Scene, intrinsics, look_at
from gem_occ_ros.labels import STATE_FREE, STATE_OCCUPIED, STATE_UNKNOWN
from gem_occ_ros.mapper import Mapper
from gem_occ_ros.types import LocalEvidence

from .conftest import iso
from .core_flat import FLAT

W, H = 160, 120


def _frame(scene: Scene, eye, target, stamp=0.0) -> Frame:
    K = intrinsics(W, H)
    T = look_at(np.asarray(eye, float), np.asarray(target, float))
    depth, labels = scene.render(K, T, W, H)
    return Frame(K, T, depth, labels, stamp)


@pytest.fixture(scope="module")
def partition_scene() -> Scene:
    # A partition wall at x 2.5..2.6 (y 0..3), a box behind it at x 3.3..3.7.
    return Scene(
        np.array([0.0, 0.0, 0.0]),
        np.array([5.0, 4.0, 2.8]),
        [Box((2.5, 0.0, 0.0), (2.6, 3.0, 2.8), 3), Box((3.3, 1.3, 0.0), (3.7, 1.7, 0.6), 10)],
    )


def test_beta_one_in_front_zero_behind():
    cfg = CoreConfig()
    s = GaussianStore(cfg.hash_cell)
    # Camera at the origin looking down +z onto a wall at z = 2; Gaussians at z = 1, 2 (on it) and 2.5 (behind).
    s.append(mu=np.array([[0, 0, 1.0], [0, 0, 2.0], [0, 0, 2.5]]), cov=np.stack([iso(0.02)] * 3), logodds=[1, 1, 1])
    K = intrinsics(W, H)
    T = np.eye(4)
    ev = LocalEvidence(
        depth=np.full((H, W), 2.0, np.float32), sem_prob=np.full((H, W, 11), 1 / 11, np.float32),
        confidence=np.ones((H, W), np.float32), valid=np.ones((H, W), bool), K=K, T_world_cam=T,
    )  # fmt: skip
    beta = free_space_beta(s, ev, cfg)
    assert beta[0] == pytest.approx(1.0)
    # On the surface: only the tail beyond the 3-sigma measurement margin, below the update threshold.
    assert beta[1] < cfg.free_min_beta and beta[2] < 1e-12
    assert apply_free_beta(s, beta, cfg) == 1
    np.testing.assert_allclose(s.logodds, [1 - cfg.dl_free, 1, 1])
    assert s.free_count.tolist() == [1, 0, 0]


def test_gaussian_long_along_the_ray_at_the_hit_gets_no_free_update():
    cfg = CoreConfig()
    s = GaussianStore(cfg.hash_cell)
    # At the wall, 3.3 cm along the viewing ray (wider than the measurement's sigma_par of 1 cm) and thin
    # across it; the same shape 0.5 m in front of the wall.
    long = np.array([0.005**2, 0.0, 0.0, 0.005**2, 0.0, 0.033**2])
    s.append(mu=np.array([[0, 0, 2.0], [0, 0, 1.5]]), cov=np.stack([long, long]), logodds=[1, 1])
    ev = LocalEvidence(
        depth=np.full((H, W), 2.0, np.float32), sem_prob=np.full((H, W, 11), 1 / 11, np.float32),
        confidence=np.ones((H, W), np.float32), valid=np.ones((H, W), bool), K=intrinsics(W, H), T_world_cam=np.eye(4),
    )  # fmt: skip
    beta = free_space_beta(s, ev, cfg)
    assert beta[0] < cfg.free_min_beta < 0.99 < beta[1]


def test_free_logodds_clamped_at_min():
    cfg = CoreConfig(logodds_min=-2.0)
    s = GaussianStore(cfg.hash_cell)
    s.append(mu=np.zeros((1, 3)), cov=iso(0.02)[None], logodds=[-1.9])
    apply_free_beta(s, np.array([1.0]), cfg)
    assert s.logodds[0] == pytest.approx(-2.0)


def test_free_cache_marks_before_hit_only():
    cfg = CoreConfig()
    cache = FreeSpaceCache(cfg.free_voxel)
    K = intrinsics(W, H)
    ev = LocalEvidence(
        depth=np.full((H, W), 2.0, np.float32), sem_prob=np.full((H, W, 11), 1 / 11, np.float32),
        confidence=np.ones((H, W), np.float32), valid=np.ones((H, W), bool), K=K, T_world_cam=np.eye(4),
    )  # fmt: skip
    # Every voxel of the frustum in front of the wall is marked.
    assert cache.integrate(ev, cfg) == len(cache) > 0
    z = np.linspace(0.2, 3.0, 57)
    free = cache.is_free(np.stack([np.zeros_like(z), np.zeros_like(z), z], axis=1))
    assert free[z < 1.8].all()
    assert not free[z >= 1.98].any()


def test_floater_seen_through_is_removed():
    scene = Scene(np.zeros(3), np.array([5.0, 4.0, 2.8]))
    m = Mapper(FLAT())
    floater = np.array([2.5, 2.0, 1.3])
    # One corrupted frame: a patch of depth put 1.5 m in front of the camera, right at the floater.
    f0 = _frame(scene, [1.0, 2.0, 1.3], floater)
    bad = f0.depth.copy()
    bad[H // 2 - 4 : H // 2 + 4, W // 2 - 4 : W // 2 + 4] = 1.5
    m.integrate_evidence([evidence_from_frame(f0, depth=bad)])
    assert m.query(floater[None]).state[0] == STATE_OCCUPIED
    # Then seen through from several views.
    for i, a in enumerate(np.linspace(-0.8, 0.8, 7)):
        eye = floater - 1.4 * np.array([np.cos(a), np.sin(a), 0.1])
        m.integrate_evidence([evidence_from_frame(_frame(scene, eye, floater, stamp=i + 1.0))])
        if i == 3:
            assert m.query(floater[None]).state[0] != STATE_OCCUPIED
    m.maintain()
    near = np.linalg.norm(m.memory.store.mu - floater, axis=1) < 0.1
    assert near.sum() == 0
    assert m.query(floater[None]).state[0] == STATE_FREE


def _front_views(scene, n=5):
    return [_frame(scene, [1.0, 0.6 + 0.4 * i, 1.2], [2.5, 1.5, 0.8], stamp=10.0 + i) for i in range(n)]


def test_box_hidden_behind_wall_stays_occupied(partition_scene):
    m = Mapper(FLAT())
    back = _frame(partition_scene, [4.6, 1.5, 1.2], [3.5, 1.5, 0.3])
    m.integrate_evidence([evidence_from_frame(back)])
    face = np.array([[3.7, y, z] for y in np.linspace(1.35, 1.65, 5) for z in np.linspace(0.1, 0.5, 5)])
    assert (m.query(face).state == STATE_OCCUPIED).all()
    lo, hi = [3.25, 1.25, -0.05], [3.75, 1.75, 0.65]
    near = np.all((m.memory.store.mu > lo) & (m.memory.store.mu < hi), axis=1)
    l_min = m.memory.store.logodds[near].min()
    for f in _front_views(partition_scene):
        m.integrate_evidence([evidence_from_frame(f)])
    m.maintain()
    assert (m.query(face).state == STATE_OCCUPIED).all()
    near = np.all((m.memory.store.mu > lo) & (m.memory.store.mu < hi), axis=1)
    # Never contradicted by the front views (merges may have combined some of them).
    assert near.sum() > 50
    assert (m.memory.store.free_count[near] == 0).all()
    assert m.memory.store.logodds[near].min() >= l_min - 1e-6


def test_behind_first_hit_is_unknown_never_free(partition_scene):
    m = Mapper(FLAT())
    for f in _front_views(partition_scene):
        m.integrate_evidence([evidence_from_frame(f)])
    rng = np.random.default_rng(0)
    behind = rng.uniform([2.65, 0.2, 0.1], [4.9, 2.9, 2.7], (3000, 3))
    r = m.query(behind)
    assert not np.any(r.state == STATE_FREE)
    assert (r.state == STATE_UNKNOWN).mean() > 0.99
    front = rng.uniform([1.3, 0.8, 0.6], [2.3, 2.2, 1.4], (1000, 3))
    assert (m.query(front).state == STATE_FREE).mean() > 0.8


def test_free_cache_from_arrays_is_sized_for_its_voxels():
    from gem_occ_ros.core.freespace import FreeSpaceCache

    rng = np.random.default_rng(3)
    ijk = np.unique(rng.integers(-40, 40, (30000, 3)), axis=0)
    pts = (ijk + 0.5) * 0.1
    cache = FreeSpaceCache(0.1)
    cache._insert(
        np.array([((i + (1 << 20)) << 42) | ((j + (1 << 20)) << 21) | (k + (1 << 20)) for i, j, k in ijk], np.int64),
        np.stack([np.ones(len(ijk), np.int64), np.full(len(ijk), -1, np.int64)], axis=1),
    )
    back = FreeSpaceCache.from_arrays(cache.arrays(), voxel=0.1)
    # At most half full, and no growth slack: <= 4 slots (96 B) per voxel, was up to 8.
    assert len(back) == len(ijk) and back.memory_bytes() <= 96 * len(ijk)
    np.testing.assert_array_equal(back.is_free(pts), cache.is_free(pts))
    assert back.is_free(pts).all()
