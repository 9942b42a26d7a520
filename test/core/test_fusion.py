"""Causal fusion (B.2): hand-computed updates, clamps, many-to-one groups, and properties."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from gem_occ_ros.core.config import CoreConfig
from gem_occ_ros.core.fusion import fuse_evidence, match_evidence
from gem_occ_ros.core.gaussian_math import moment_merge, sym6_to_mat
from gem_occ_ros.core.store import GaussianStore
from gem_occ_ros.labels import NUM_CLASSES

from .conftest import batch, iso, one_hot

# Wide hash and gate: every evidence below matches the single prior Gaussian, nothing is capped.
WIDE = {"hash_cell": 2.0, "match_radius": 0.5, "merge_radius": 0.5, "tau_m": 1000.0, "max_sigma": 0.5}


def _prior(cfg: CoreConfig, *, mu=(0.0, 0.0, 0.0), sigma=0.02, w=2.0, l=1.0, label=3, n=3) -> GaussianStore:
    s = GaussianStore(cfg.hash_cell)
    s.append(
        mu=np.array([mu]), cov=iso(sigma)[None], weight=[w], logodds=[l], prob=one_hot(label, 0.9)[None], count=[n]
    )
    return s


def test_fusion_of_two_gaussians_by_hand():
    cfg = CoreConfig(decay=0.5, dl_occ=0.85)
    s = _prior(cfg)
    b = batch([[0.01, 0, 0]], [iso(0.01)], [one_hot(5)], [0.5])
    st_ = fuse_evidence(s, b, cfg, stamp=7.0)
    assert (st_.matched, st_.updated, st_.inserted) == (1, 1, 0)
    # a = lambda w = 1.0, w' = 1.5; mu = 0.5 * 0.01 / 1.5 along x.
    assert s.weight[0] == pytest.approx(1.5)
    np.testing.assert_allclose(s.mu[0], [0.01 / 3, 0, 0], atol=1e-8)
    _, _, ref = moment_merge([1.0, 0.5], [[0, 0, 0], [0.01, 0, 0]], [np.diag([4e-4] * 3), np.diag([1e-4] * 3)])
    np.testing.assert_allclose(sym6_to_mat(s.cov[0]), ref, rtol=1e-5)
    # Sigma_xx by hand: (1*(4e-4 + (0.01/3)^2) + 0.5*(1e-4 + (0.02/3)^2)) / 1.5
    assert s.cov[0, 0] == pytest.approx((4e-4 + (0.01 / 3) ** 2 + 0.5 * (1e-4 + (0.02 / 3) ** 2)) / 1.5, rel=1e-5)
    p = (one_hot(3, 0.9) + 0.5 * one_hot(5)) / 1.5
    np.testing.assert_allclose(s.prob[0], p, rtol=1e-6)
    assert s.logodds[0] == pytest.approx(1.0 + 0.5 * 0.85)
    assert s.count[0] == 4 and s.stamp[0] == 7.0


def test_logodds_clamped_at_max():
    cfg = CoreConfig(logodds_max=3.5)
    s = _prior(cfg, l=3.4)
    fuse_evidence(s, batch([[0.0, 0, 0]], [iso(0.02)], [one_hot(3)], [1.0]), cfg)
    assert s.logodds[0] == pytest.approx(3.5)


def test_gate_rejects_far_and_implausible_evidence():
    cfg = CoreConfig()
    s = _prior(cfg, sigma=0.005)
    # 2 cm off a 5 mm Gaussian: d_M = 16 > tau_m = 9, although within match_radius.
    b = batch([[0.02, 0, 0], [0.001, 0, 0], [0.5, 0, 0]], [iso(0.01)] * 3, [one_hot(3)] * 3, [1, 1, 1])
    np.testing.assert_array_equal(match_evidence(s, b, cfg), [-1, 0, -1])


def test_closest_in_mahalanobis_wins():
    cfg = CoreConfig()
    s = GaussianStore(cfg.hash_cell)
    # Evidence at x=0.012: nearer to g0 in metres, but g1 is wide so its d_M is smaller.
    s.append(mu=np.array([[0.0, 0, 0], [0.03, 0, 0]]), cov=np.stack([iso(0.006), iso(0.03)]))
    b = batch([[0.012, 0, 0]], [iso(0.01)], [one_hot(3)], [1.0])
    assert match_evidence(s, b, cfg)[0] == 1


def test_several_evidences_into_one_gaussian_is_one_merged_update():
    cfg = CoreConfig(decay=0.9, **WIDE)
    s = _prior(cfg, w=2.0, l=0.0)
    mus = [[0.01, 0, 0], [0, 0.01, 0], [0, 0, -0.01]]
    etas = [1.0, 0.5, 0.25]
    b = batch(mus, [iso(0.01)] * 3, [one_hot(3)] * 3, etas)
    fuse_evidence(s, b, cfg)
    W, mu, cov = moment_merge([1.8, *etas], [[0, 0, 0], *mus], [np.diag([4e-4] * 3)] + [np.diag([1e-4] * 3)] * 3)
    assert s.weight[0] == pytest.approx(W)
    np.testing.assert_allclose(s.mu[0], mu, atol=1e-7)
    np.testing.assert_allclose(sym6_to_mat(s.cov[0]), cov, rtol=1e-5)
    assert s.logodds[0] == pytest.approx(np.mean(etas) * cfg.dl_occ)  # one observation's worth
    assert s.count[0] == 4


def test_unmatched_evidence_is_binned_into_new_gaussians():
    cfg = CoreConfig(insert_voxel=0.03)
    s = GaussianStore(cfg.hash_cell)
    b = batch(
        [[0.001, 0.001, 0.001], [0.011, 0.001, 0.001], [1.0, 1.0, 1.0]], [iso(0.01)] * 3, [one_hot(2)] * 3, [1, 0.5, 1]
    )
    st_ = fuse_evidence(s, b, cfg)
    assert st_.inserted == 2 and s.n == 2
    np.testing.assert_allclose(s.mu[0], [0.001 + 0.01 / 3, 0.001, 0.001], atol=1e-7)
    assert s.logodds[0] == pytest.approx(0.75 * cfg.dl_occ)
    assert s.weight[0] == pytest.approx(1.5) and s.count[0] == 1


def test_covariance_is_capped_at_max_sigma():
    cfg = CoreConfig(max_sigma=0.02, insert_voxel=0.03)
    s = GaussianStore(cfg.hash_cell)
    fuse_evidence(s, batch([[0.0, 0, 0], [0.029, 0.029, 0.029]], [iso(0.02)] * 2, [one_hot(2)] * 2, [1, 1]), cfg)
    assert s.n == 1
    assert (s.cov[0, 0] + s.cov[0, 3] + s.cov[0, 5]) / 3 == pytest.approx(0.02**2, rel=1e-5)


_pts = st.lists(
    st.tuples(
        st.floats(-0.02, 0.02), st.floats(-0.02, 0.02), st.floats(-0.02, 0.02),
        st.floats(0.005, 0.03), st.integers(1, NUM_CLASSES),
    ),
    min_size=2, max_size=6,
)  # fmt: skip


@settings(max_examples=25, deadline=None)
@given(_pts, st.randoms(use_true_random=False))
def test_order_independent_for_equal_weights_and_no_decay(evs, rnd):
    cfg = CoreConfig(decay=1.0, logodds_max=20.0, **WIDE)
    frames = [batch([e[:3]], [iso(e[3])], [one_hot(e[4], 0.8)], [1.0]) for e in evs]
    a, b = _prior(cfg), _prior(cfg)
    for f in frames:
        fuse_evidence(a, f, cfg)
    perm = list(range(len(frames)))
    rnd.shuffle(perm)
    for i in perm:
        fuse_evidence(b, frames[i], cfg)
    assert a.n == b.n == 1
    for k in ("mu", "cov", "prob", "weight", "logodds"):
        np.testing.assert_allclose(getattr(a, k), getattr(b, k), rtol=1e-4, atol=1e-8)


@settings(max_examples=25, deadline=None)
@given(_pts, st.floats(0.0, 1.0), st.integers(0, 2**31 - 1))
def test_covariance_spd_and_prob_distribution(evs, lam, seed):
    cfg = CoreConfig(decay=lam)
    rng = np.random.default_rng(seed)
    s = _prior(cfg)
    for e in evs:
        A = rng.normal(size=(3, 3)) * e[3]
        C = A @ A.T + 1e-6 * np.eye(3)
        p = rng.dirichlet(np.ones(NUM_CLASSES))
        fuse_evidence(s, batch([e[:3]], [C[[0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]]], [p], [rng.uniform(0.05, 1)]), cfg)
    assert np.all(np.linalg.eigvalsh(sym6_to_mat(s.cov.astype(np.float64))) > 0)
    assert np.all(s.prob >= 0)
    np.testing.assert_allclose(s.prob.sum(axis=1), 1.0, rtol=1e-5)


@settings(max_examples=20, deadline=None)
@given(_pts, st.integers(0, 2**31 - 1))
def test_rigid_transform_changes_only_the_frame(evs, seed):
    cfg = CoreConfig(decay=0.9, **WIDE)
    R = Rotation.random(random_state=seed).as_matrix()
    t = np.random.default_rng(seed).uniform(-3, 3, 3)
    covs = [sym6_to_mat(iso(e[3])) * np.diag([1.0, 0.5, 2.0]) for e in evs]

    def run(Rm, tv):
        s = _prior(cfg, mu=tuple(tv))
        for e, C in zip(evs, covs):
            Cw = Rm @ C @ Rm.T
            fuse_evidence(
                s,
                batch(
                    [Rm @ np.array(e[:3]) + tv], [Cw[[0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]]], [one_hot(e[4])], [0.7]
                ),
                cfg,
            )
        return s

    a, b = run(np.eye(3), np.zeros(3)), run(R, t)
    np.testing.assert_allclose(b.mu[0], R @ a.mu[0] + t, atol=1e-5)
    np.testing.assert_allclose(sym6_to_mat(b.cov[0]), R @ sym6_to_mat(a.cov[0]) @ R.T, atol=1e-8)
    np.testing.assert_allclose(b.prob, a.prob, rtol=1e-5)
    np.testing.assert_allclose(b.logodds, a.logodds, rtol=1e-6)


def _brute_force_match(s: GaussianStore, ev_mu: np.ndarray, cfg: CoreConfig) -> np.ndarray:
    # Every Gaussian within match_radius, smallest d_M below tau_m, ties to the lower index.
    out = np.full(len(ev_mu), -1, dtype=np.int64)
    mu, prec = s.mu.astype(np.float64), s.prec
    for i, x in enumerate(ev_mu):
        d = x - mu
        near = np.flatnonzero((d * d).sum(axis=1) <= cfg.match_radius**2)
        best, bestd = -1, cfg.tau_m
        for g in near:
            p = prec[g]
            e = d[g]
            dm = (
                p[0] * e[0] ** 2
                + p[3] * e[1] ** 2
                + p[5] * e[2] ** 2
                + 2 * (p[1] * e[0] * e[1] + p[2] * e[0] * e[2] + p[4] * e[1] * e[2])
            )
            if dm < bestd or (dm == bestd and g < best):
                best, bestd = int(g), dm
        out[i] = best
    return out


@pytest.mark.parametrize("crowd", [40, 2000])
def test_match_equals_a_search_over_all_gaussians(crowd):
    """Evidence in pixel-like order (short steps, then jumps) over a surface, a crowded spot and empty
    space matches what an exhaustive search finds; the crowded spot holds more candidates than a run's
    buffer, so both paths of the matcher are covered."""
    cfg = CoreConfig()
    rng = np.random.default_rng(3)
    surface = np.c_[rng.uniform(0, 1, (3000, 2)), rng.normal(0, 0.004, 3000)]
    spot = rng.normal([0.5, 0.5, 0.0], 0.01, (crowd, 3))
    s = GaussianStore(cfg.hash_cell)
    s.append(mu=np.vstack([surface, spot]), cov=np.stack([iso(s_) for s_ in rng.uniform(0.004, 0.02, 3000 + crowd)]))
    rows = [np.c_[np.linspace(0, 1, 400), np.full(400, y), rng.normal(0, 0.01, 400)] for y in np.linspace(0, 1, 12)]
    ev = np.vstack([*rows, rng.normal([0.5, 0.5, 0.0], 0.01, (300, 3)), rng.uniform(2, 3, (50, 3))])
    b = batch(ev, [iso(0.01)] * len(ev), [one_hot(3)] * len(ev), [1.0] * len(ev))
    got = match_evidence(s, b, cfg)
    np.testing.assert_array_equal(got, _brute_force_match(s, ev, cfg))
    assert (got >= 0).sum() > len(ev) // 2
