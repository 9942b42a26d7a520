"""Formulas of gaussian_math against hand-computed values."""

from __future__ import annotations

import math

import numpy as np

from gem_occ_ros.core.gaussian_math import moment_merge, precisions, sym6_to_mat, symmetric_kl


def test_moment_merge_two_gaussians_by_hand():
    # Two isotropic 1D-offset Gaussians, weights 1 and 3: mean 0.75 along x; Sigma_xx = (1*(1+0.75^2) + 3*(1+0.25^2))/4.
    w, mu, cov = moment_merge([1.0, 3.0], [[0, 0, 0], [1, 0, 0]], [np.eye(3), np.eye(3)])
    assert w == 4.0
    np.testing.assert_allclose(mu, [0.75, 0, 0])
    assert math.isclose(cov[0, 0], (1 + 0.5625 + 3 * (1 + 0.0625)) / 4)
    assert math.isclose(cov[1, 1], 1.0) and math.isclose(cov[0, 1], 0.0)


def test_symmetric_kl_by_hand():
    p = np.array([0.5, 0.5])
    q = np.array([0.9, 0.1])
    by_hand = (
        0.5 * math.log(0.5 / 0.9) + 0.5 * math.log(0.5 / 0.1) + 0.9 * math.log(0.9 / 0.5) + 0.1 * math.log(0.1 / 0.5)
    )
    assert math.isclose(float(symmetric_kl(p, q, eps=0.0)), by_hand, rel_tol=1e-12)
    assert float(symmetric_kl(p, p)) == 0.0
    assert math.isclose(float(symmetric_kl(p, q)), float(symmetric_kl(q, p)))


def test_precisions_invert_spd():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(50, 3, 3))
    S = A @ A.transpose(0, 2, 1) + 0.1 * np.eye(3)
    c6 = S[:, [0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]]
    P = sym6_to_mat(precisions(c6.astype(np.float32)))
    np.testing.assert_allclose(P @ S, np.broadcast_to(np.eye(3), S.shape), atol=1e-4)
