"""Evidence Gaussians from one observation: centres, ray-aligned covariances, validity."""

from __future__ import annotations

import numpy as np
import pytest

from gem_occ_ros.core.config import CoreConfig
from gem_occ_ros.core.evidence import build_evidence, clean_depth
from gem_occ_ros.core.gaussian_math import sym6_to_mat
from gem_occ_ros.errors import InputError
from gem_occ_ros.labels import NUM_CLASSES
from gem_occ_ros.types import LocalEvidence


def _ev(depth, *, T=None, conf=1.0, sigma=None):
    h, w = depth.shape
    K = np.array([[100.0, 0, 2.0], [0, 100.0, 1.0], [0, 0, 1]])
    return LocalEvidence(
        depth=depth.astype(np.float32),
        sem_prob=np.full((h, w, NUM_CLASSES), 2.0, np.float32),  # unnormalized on purpose
        confidence=np.full((h, w), conf, np.float32),
        valid=np.ones((h, w), bool),
        K=K,
        T_world_cam=np.eye(4) if T is None else T,
        depth_sigma=sigma,
    )


def test_centre_and_ray_aligned_covariance():
    cfg = CoreConfig(min_sigma=0.001, max_sigma=0.5, noise_model="constant", noise_a=0.05)
    d = np.zeros((3, 5))
    d[1, 4] = 2.0  # pixel u=4, v=1: ray (0.02, 0, 1)
    b = build_evidence(_ev(d), cfg)
    assert len(b) == 1
    np.testing.assert_allclose(b.mu[0], [0.04, 0.0, 2.0])
    S = sym6_to_mat(b.cov[0])
    r = np.array([0.02, 0.0, 1.0]) / np.linalg.norm([0.02, 0, 1])
    # sigma_par = 0.05 along the ray; sigma_perp = range / f = 2 * |(0.02, 0, 1)| / 100 across it.
    assert r @ S @ r == pytest.approx(0.05**2)
    perp = np.cross(r, [0, 1, 0])
    perp /= np.linalg.norm(perp)
    assert perp @ S @ perp == pytest.approx((2 * np.linalg.norm([0.02, 0, 1]) / 100) ** 2)
    np.testing.assert_allclose(b.prob[0], np.full(NUM_CLASSES, 1 / NUM_CLASSES), rtol=1e-6)


def test_invalid_depth_is_dropped_and_stride_applies():
    cfg = CoreConfig(max_range=5.0)
    d = np.full((4, 6), 1.0)
    d[0, 0], d[0, 2], d[2, 0] = 0.0, np.nan, 7.0
    assert len(build_evidence(_ev(d), cfg)) == 24 - 3
    assert len(build_evidence(_ev(d), CoreConfig(pixel_stride=2))) == 6 - 3
    assert len(build_evidence(_ev(d, conf=0.0), cfg)) == 0


def test_predicted_sigma_and_noise_model():
    d = np.full((2, 2), 2.0)
    cfg = CoreConfig(noise_model="quadratic", noise_a=0.01, noise_b=0.01, min_sigma=0.001)
    _, sig = clean_depth(_ev(d), cfg)
    np.testing.assert_allclose(sig, 0.01 + 0.01 * 4.0)
    _, sig = clean_depth(_ev(d, sigma=np.full((2, 2), 0.2, np.float32)), cfg)
    np.testing.assert_allclose(sig, 0.2)


def test_world_transform_applies():
    T = np.eye(4)
    T[:3, 3] = (1.0, 2.0, 3.0)
    d = np.zeros((3, 5))
    d[1, 2] = 1.5
    b = build_evidence(_ev(d, T=T), CoreConfig())
    np.testing.assert_allclose(b.mu[0], [1.0, 2.0, 4.5])


def test_bad_shapes_raise_input_error():
    ev = _ev(np.ones((3, 5)))
    ev.confidence = np.ones((2, 2), np.float32)
    with pytest.raises(InputError, match="confidence"):
        build_evidence(ev, CoreConfig())


def _tilted_plane(h=21, w=21, slope=0.8):
    # Camera-frame plane z = 2 + slope * x, rendered through the test intrinsics (centre pixel at u=10, v=10).
    K = np.array([[100.0, 0, 10.0], [0, 100.0, 10.0], [0, 0, 1]])
    u = np.meshgrid(np.arange(w), np.arange(h))[0]
    xc = (u - K[0, 2]) / K[0, 0]
    depth = 2.0 / (1.0 - slope * xc)
    ev = LocalEvidence(
        depth=depth.astype(np.float32), sem_prob=np.zeros((h, w, NUM_CLASSES), np.float32),
        confidence=np.ones((h, w), np.float32), valid=np.ones((h, w), bool), K=K, T_world_cam=np.eye(4),
    )  # fmt: skip
    normal = np.array([slope, 0.0, -1.0]) / np.hypot(slope, 1.0)
    return ev, normal


def _thin_cfg(axis: str) -> CoreConfig:
    # Depth noise below both floors: sigma_par = 0.008 m, sigma_perp = 0.02 m.
    return CoreConfig(thin_axis=axis, min_sigma=0.02, min_sigma_par=0.008, noise_model="constant", noise_a=0.001)


def _thin_axis(cov6):
    vals, vecs = np.linalg.eigh(sym6_to_mat(cov6))
    return vals[0], vecs[:, 0]


def test_thin_axis_along_the_surface_normal_or_the_ray():
    ev, normal = _tilted_plane()
    centre = 10 * 21 + 10
    var, axis = _thin_axis(build_evidence(ev, _thin_cfg("normal")).cov[centre])
    # The plane seen at 39 degrees incidence: the thin axis follows its normal, not the ray (0, 0, 1).
    assert abs(axis @ normal) > np.cos(np.radians(1.0))
    assert var == pytest.approx(0.008**2, rel=1e-3)
    var, axis = _thin_axis(build_evidence(ev, _thin_cfg("ray")).cov[centre])
    assert abs(axis[2]) > np.cos(np.radians(0.1)) and var == pytest.approx(0.008**2, rel=1e-3)


def test_thin_axis_falls_back_to_the_ray_at_a_depth_edge():
    ev, _ = _tilted_plane()
    d = np.asarray(ev.depth).copy()
    # A pixel on its own in front of the plane: no neighbour on its surface, so no normal.
    d[10, 10] = 1.0
    ev.depth = d
    b = build_evidence(ev, _thin_cfg("normal"))
    var, axis = _thin_axis(b.cov[10 * 21 + 10])
    assert abs(axis[2]) > np.cos(np.radians(0.1)) and var == pytest.approx(0.008**2, rel=1e-3)
