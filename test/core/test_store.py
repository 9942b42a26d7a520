"""GaussianStore: partitioning keeps every part a working store with its own hash."""

from __future__ import annotations

import numpy as np

from gem_occ_ros.core.config import CoreConfig
from gem_occ_ros.core.fusion import match_evidence
from gem_occ_ros.core.store import GaussianStore

from .conftest import batch, iso, one_hot


def _grid_store(cfg):
    s = GaussianStore(cfg.hash_cell, capacity=4)
    g = np.stack(np.meshgrid(np.arange(10), np.arange(10), np.arange(3), indexing="ij"), -1).reshape(-1, 3) * 0.07
    s.append(mu=g, cov=np.tile(iso(0.01), (len(g), 1)))
    return s, g


def _self_match(s, cfg):
    b = batch(s.mu, s.cov, np.tile(one_hot(3), (s.n, 1)), np.ones(s.n))
    return match_evidence(s, b, cfg)


def test_each_gaussian_is_found_by_its_own_centre():
    cfg = CoreConfig()
    s, _ = _grid_store(cfg)
    np.testing.assert_array_equal(_self_match(s, cfg), np.arange(s.n))


def test_subset_extend_remove():
    cfg = CoreConfig()
    s, g = _grid_store(cfg)
    left = g[:, 0] < 0.3
    a, b = s.subset(left), s.subset(~left)
    assert a.n + b.n == s.n
    np.testing.assert_array_equal(_self_match(a, cfg), np.arange(a.n))
    a.extend(b)
    assert a.n == s.n
    np.testing.assert_array_equal(_self_match(a, cfg), np.arange(a.n))
    assert s.remove(left) == int(left.sum())
    np.testing.assert_allclose(s.mu, b.mu)
    np.testing.assert_array_equal(_self_match(s, cfg), np.arange(s.n))
    lo, hi = s.bounds()
    np.testing.assert_allclose(lo, g[~left].min(0), atol=1e-6)
    np.testing.assert_allclose(hi, g[~left].max(0), atol=1e-6)


def test_moved_gaussians_are_relinked():
    cfg = CoreConfig()
    s, _ = _grid_store(cfg)
    s.mu[5] += (0.4, 0.0, 0.0)
    assert s.relink(np.array([5])) == 1
    np.testing.assert_array_equal(_self_match(s, cfg), np.arange(s.n))


def test_memory_accounting():
    cfg = CoreConfig()
    s, _ = _grid_store(cfg)
    assert s.bytes_per_gaussian() == 12 + 24 + 4 + 44 + 4 + 4 + 2 + 8 + 8 + 4
    assert s.memory_bytes() >= s.n * s.bytes_per_gaussian()


def test_hash_after_removals_is_sized_by_cells_not_gaussians():
    cfg = CoreConfig()
    rng = np.random.default_rng(0)
    # 20k Gaussians in a 0.4 m cube: many per 0.1 m hash cell.
    s = GaussianStore(cfg.hash_cell)
    mu = rng.uniform(0.0, 0.4, (20000, 3))
    s.append(mu=mu, cov=np.tile(iso(0.01), (len(mu), 1)))
    s.remove(np.arange(0, s.n, 2))
    assert s.n == 10000
    cells = len(np.unique(np.floor(s.mu / cfg.hash_cell).astype(int), axis=0))
    table = s.hash_state()["keys"]
    assert len(table) <= 8 * max(cells, 16), (len(table), cells)  # was 4 slots per Gaussian: 40k
    np.testing.assert_array_equal(_self_match(s, cfg), np.arange(s.n))
