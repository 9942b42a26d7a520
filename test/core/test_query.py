"""Queries: kappa and P_occ by hand, P_sem, states, the dense box layout, and IoU on the analytic room."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gem_occ_ros.bench.room import surface_voxels
from gem_occ_ros.core.config import CoreConfig
from gem_occ_ros.core.query import box_centres, cell_variance, query_box, query_points
from gem_occ_ros.core.store import GaussianStore
from gem_occ_ros.errors import InputError
from gem_occ_ros.labels import STATE_FREE, STATE_OCCUPIED, STATE_UNKNOWN

from .conftest import iso, one_hot


def _two(cfg):
    s = GaussianStore(cfg.hash_cell)
    s.append(
        mu=np.array([[0.0, 0, 0], [0.04, 0, 0]]),
        cov=np.stack([iso(0.02), iso(0.01)]),
        logodds=[math.log(3.0), 0.0],  # pi = 0.75 and 0.5
        prob=np.stack([one_hot(3), one_hot(8)]),
    )
    return s


def test_kappa_and_pocc_by_hand():
    cfg = CoreConfig(tau_occ=0.5)
    s = _two(cfg)
    r = query_points(s, None, np.array([[0.02, 0, 0], [0.0, 0, 0], [1.0, 1.0, 1.0]]), cfg)
    k1 = math.exp(-0.5 * (0.02 / 0.02) ** 2)  # x=0.02: 1 sigma from g0
    k2 = math.exp(-0.5 * (0.02 / 0.01) ** 2)  # and 2 sigma from g1
    p = 1 - (1 - 0.75 * k1) * (1 - 0.5 * k2)
    assert r.p_occ[0] == pytest.approx(p, rel=1e-5)
    # At x=0, g1 is 4 sigma away: beyond the 3-sigma cutoff, so only g0 counts: P_occ = pi_0.
    assert r.p_occ[1] == pytest.approx(0.75, rel=1e-6)
    w1, w2 = 0.75 * k1, 0.5 * k2
    assert r.label_prob[0] == pytest.approx((w1 * 1.0) / (w1 + w2), rel=1e-4)
    assert p < 0.5  # just below tau_occ: UNKNOWN (no free cache given), label 0
    assert r.state.tolist() == [STATE_UNKNOWN, STATE_OCCUPIED, STATE_UNKNOWN]
    assert r.label.tolist() == [0, 3, 0]
    assert r.p_occ[2] == 0 and r.label_prob[2] == 0


def test_threshold_and_label_only_where_occupied():
    cfg = CoreConfig(tau_occ=0.8)
    r = query_points(_two(cfg), None, np.array([[0.0, 0, 0]]), cfg)
    assert r.state[0] == STATE_UNKNOWN and r.label[0] == 0 and r.label_prob[0] > 0.9


def _widened(s: GaussianStore, res: float) -> GaussianStore:
    """The same Gaussians with the variance of a uniform cell of side ``res`` added on every axis."""
    out = GaussianStore(s.cell_size)
    cov = s.cov.astype(np.float64).copy()
    cov[:, [0, 3, 5]] += cell_variance(res)
    out.append(mu=s.mu.copy(), cov=cov, logodds=s.logodds.copy(), prob=s.prob.copy())
    return out


def test_box_cells_answer_as_point_queries_of_cell_widened_gaussians():
    # Without free space a box cell is the point query at its centre of the Gaussians widened by res^2 / 12.
    cfg = CoreConfig()
    s = _two(cfg)
    bmin, bmax, res = np.array([-0.1, -0.05, -0.075]), np.array([0.1, 0.05, 0.05]), 0.025
    shape, r = query_box(s, None, bmin, bmax, res, cfg)
    assert shape == (8, 4, 5)
    centres = box_centres(bmin, shape, res)
    i, j, k = 3, 1, 2
    np.testing.assert_allclose(centres[(i * shape[1] + j) * shape[2] + k], bmin + (np.array([i, j, k]) + 0.5) * res)
    rp = query_points(_widened(s, res), None, centres, cfg)
    assert (r.p_occ >= query_points(s, None, centres, cfg).p_occ - 1e-6).all()  # a cell holds its centre
    np.testing.assert_allclose(r.p_occ, rp.p_occ, rtol=1e-5, atol=1e-7)
    np.testing.assert_array_equal(r.state, rp.state)
    np.testing.assert_array_equal(r.label, rp.label)


def test_a_box_next_to_a_gaussian_sees_its_tail_as_point_queries_do():
    # The box starts 1.5 sigma beyond the centre of g0 (x = 0.03..0.2): g0 and g1 lie outside the box, yet both
    # reach its first cells, which must read as the point queries at those centres do.
    cfg = CoreConfig()
    s = _two(cfg)
    bmin, bmax, res = np.array([0.03, -0.05, -0.05]), np.array([0.2, 0.05, 0.05]), 0.01
    shape, r = query_box(s, None, bmin, bmax, res, cfg)
    rp = query_points(_widened(s, res), None, box_centres(bmin, shape, res), cfg)
    assert r.p_occ.max() > 0.3  # the tails are in the box
    np.testing.assert_allclose(r.p_occ, rp.p_occ, rtol=1e-5, atol=1e-7)
    np.testing.assert_array_equal(r.label, rp.label)


def test_a_box_sees_the_far_tail_of_a_wide_flat_gaussian_centred_beyond_one_hash_cell():
    # A surface Gaussian within the rms bound (0.04 m along the surface, 0.005 m across: rms 0.033) reaches
    # 3 sigma = 0.12 m, past one 0.1 m hash cell: centred 0.11 m before the box, it still adds to the box's
    # first cells, by the formula.
    cfg = CoreConfig()
    s = GaussianStore(cfg.hash_cell)
    s.append(
        mu=np.array([[-0.11, 0.0, 0.0]]),
        cov=np.array([[0.04**2, 0, 0, 0.04**2, 0, 0.005**2]]),
        logodds=[0.0],
        prob=one_hot(3)[None],
    )
    shape, r = query_box(s, None, np.array([0.0, -0.005, -0.005]), np.array([0.05, 0.005, 0.005]), 0.01, cfg)
    assert shape == (5, 1, 1)
    # pi = 0.5 at the first cell centre (x = 0.005), the covariance widened by the cell's variance.
    expected = 0.5 * math.exp(-0.5 * 0.115**2 / (0.04**2 + 0.01**2 / 12))
    assert r.p_occ[0] == pytest.approx(expected, rel=1e-4)


def test_bad_queries_raise_input_error():
    cfg = CoreConfig()
    s = _two(cfg)
    with pytest.raises(InputError, match="points"):
        query_points(s, None, np.zeros((4, 2)), cfg)
    with pytest.raises(InputError, match="NaN"):
        query_points(s, None, np.array([[np.nan, 0, 0]]), cfg)
    with pytest.raises(InputError, match="bbox_max"):
        query_box(s, None, np.zeros(3), np.array([1.0, -1.0, 1.0]), 0.1, cfg)
    with pytest.raises(InputError, match="resolution"):
        query_box(s, None, np.zeros(3), np.ones(3), 0.0, cfg)


def _occupied_voxels(m, scene, res=0.05):
    bmin = np.floor(scene.lo / res) * res - res
    bmax = np.ceil(scene.hi / res) * res + res
    shape, r = m.query_box(bmin, bmax, res)
    occ = np.flatnonzero(r.state == STATE_OCCUPIED)
    _, ny, nz = shape
    idx = np.stack([occ // (ny * nz), (occ // nz) % ny, occ % nz], axis=1) + np.round(bmin / res).astype(int)
    return set(map(tuple, idx.tolist()))


def test_room_surfaces_recovered_iou(mapped_room, room_frames_qvga, scene):
    gt = surface_voxels(room_frames_qvga, resolution=0.05)
    pred = _occupied_voxels(mapped_room, scene)
    iou = len(gt & pred) / len(gt | pred)
    assert iou >= 0.9, f"IoU {iou:.3f} ({len(pred)} predicted, {len(gt)} true)"


def test_room_labels_match_surfaces(mapped_room, room_frames_qvga):
    f = room_frames_qvga[5]
    v, u = np.mgrid[0 : f.depth.shape[0] : 7, 0 : f.depth.shape[1] : 7]
    z = f.depth[v, u].ravel().astype(np.float64)
    pc = np.stack([(u.ravel() - f.K[0, 2]) / f.K[0, 0] * z, (v.ravel() - f.K[1, 2]) / f.K[1, 1] * z, z], axis=1)
    pw = pc @ f.T[:3, :3].T + f.T[:3, 3]
    r = mapped_room.query(pw)
    occ = r.state == STATE_OCCUPIED
    assert occ.mean() > 0.95
    assert (r.label[occ] == f.labels[v, u].ravel()[occ]).mean() > 0.9


def test_room_free_inside_never_outside(mapped_room, scene):
    rng = np.random.default_rng(1)
    inner = rng.uniform(scene.lo + 0.5, scene.hi - 0.5, (4000, 3))
    r = mapped_room.query(inner)
    assert (r.state == STATE_FREE).mean() > 0.3
    # Points 5..50 cm beyond a wall, floor or ceiling: behind every first hit, so never FREE.
    out = rng.uniform(scene.lo - 0.5, scene.hi + 0.5, (20000, 3))
    dist = np.maximum(scene.lo - out, out - scene.hi).max(axis=1)
    out = out[dist > 0.05]
    assert not np.any(mapped_room.query(out).state == STATE_FREE)


@pytest.mark.parametrize("res", [0.1, 0.2])
def test_coarse_box_keeps_a_thin_wall_that_centre_sampling_misses(res):
    # A wall of 1.5 cm Gaussians at x = 0.02: >= 2 sigma from every 0.1 / 0.2 m cell centre, 2 cm inside
    # its cell (a dense wall near a cell face reaches both cells when no free space tells its side).
    cfg = CoreConfig()
    s = GaussianStore(cfg.hash_cell)
    ys, zs = np.meshgrid(np.arange(0.0, 0.4, 0.02), np.arange(0.0, 0.4, 0.02), indexing="ij")
    n = ys.size
    s.append(
        mu=np.stack([np.full(n, 0.02), ys.ravel(), zs.ravel()], axis=1),
        cov=np.repeat(iso(0.015)[None], n, axis=0),
        logodds=np.full(n, 2.0),
        prob=np.repeat(one_hot(3)[None], n, axis=0),
    )
    lo, hi = np.array([-0.2, 0.0, 0.0]), np.array([0.2, 0.4, 0.4])
    shape, r = query_box(s, None, lo, hi, res, cfg)
    state = r.state.reshape(shape)
    wall_i = int((0.02 - lo[0]) // res)
    assert (state[wall_i] == STATE_OCCUPIED).all(), "the coarse cells holding the wall must be occupied"
    assert (r.label.reshape(shape)[wall_i] == 3).all()
    assert (np.delete(state, wall_i, axis=0) != STATE_OCCUPIED).all(), "cells away from the wall stay empty"
    # Centre sampling alone (what a point query at the cell centres sees) finds nothing there.
    centres = box_centres(lo, shape, res)
    assert (query_points(s, None, centres, cfg).state != STATE_OCCUPIED).all()


def test_a_box_too_coarse_to_supersample_is_refused_naming_it():
    store = GaussianStore(0.1)
    for res in (100.0, 1e6):  # one coarse cell = (res / 0.05)^3 sub-cells
        with pytest.raises(InputError, match="sub-cells"):
            query_box(store, None, np.zeros(3), np.ones(3), res, CoreConfig())
