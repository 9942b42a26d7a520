"""Merge and prune (B.3)."""

from __future__ import annotations

import numpy as np
import pytest

from gem_occ_ros.core.config import CoreConfig
from gem_occ_ros.core.gaussian_math import moment_merge, sym6_to_mat
from gem_occ_ros.core.maintenance import maintain, prune_mask
from gem_occ_ros.core.store import GaussianStore
from gem_occ_ros.labels import NUM_CLASSES

from .conftest import iso, one_hot


def _pair(cfg, *, labels=(3, 3), dx=0.01):
    s = GaussianStore(cfg.hash_cell)
    s.append(
        mu=np.array([[0.0, 0, 0], [dx, 0, 0]]),
        cov=np.stack([iso(0.01), iso(0.01)]),
        weight=[1.0, 3.0],
        logodds=[1.0, 2.0],
        prob=np.stack([one_hot(labels[0], 0.9), one_hot(labels[1], 0.9)]),
        count=[2, 5],
    )
    return s


def test_merge_compatible_pair_by_hand():
    cfg = CoreConfig()
    s = _pair(cfg)
    st = maintain(s, cfg)
    assert (st.merged, st.pruned, s.n) == (1, 0, 1)
    W, mu, cov = moment_merge([1, 3], [[0, 0, 0], [0.01, 0, 0]], [np.eye(3) * 1e-4] * 2)
    np.testing.assert_allclose(s.mu[0], mu, atol=1e-8)
    np.testing.assert_allclose(sym6_to_mat(s.cov[0]), cov, rtol=1e-5)
    assert s.weight[0] == W and s.logodds[0] == pytest.approx(1.75) and s.count[0] == 5


def test_no_merge_across_semantics_or_distance():
    cfg = CoreConfig()
    assert maintain(_pair(cfg, labels=(3, 8)), cfg).merged == 0  # symmetric KL far above tau_sem
    assert maintain(_pair(cfg, dx=0.05), cfg).merged == 0  # beyond merge_radius


def test_prune_rules():
    cfg = CoreConfig()
    s = GaussianStore(cfg.hash_cell)
    s.append(
        mu=np.arange(12, dtype=float).reshape(4, 3),
        logodds=[-1.5, -0.1, 1.0, 1.0],
        free_count=[0, 5, 5, 0],
        prob=np.stack([one_hot(3)] * 3 + [np.full(NUM_CLASSES, 1 / NUM_CLASSES)]),
        count=[1, 1, 1, 3],
    )
    np.testing.assert_array_equal(prune_mask(s, np.arange(4), cfg), [True, True, False, True])
    assert maintain(s, cfg).pruned == 3 and s.n == 1 and s.logodds[0] == 1.0


def test_budget_bounds_a_call_and_cursor_walks_round():
    cfg = CoreConfig()
    s = GaussianStore(cfg.hash_cell)
    s.append(mu=np.arange(30, dtype=float).reshape(10, 3), logodds=[-5.0] * 10)
    st = maintain(s, cfg, budget=4)
    assert st.visited == 4 and st.pruned == 4 and s.n == 6
    st = maintain(s, cfg, cursor=st.cursor, budget=4)
    assert st.pruned == 4 and s.n == 2
