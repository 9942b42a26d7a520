"""Mapper: integrate through a predictor, input validation, groups, reset, stats, rigid invariance."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from gem_occ_ros.bench.room import Frame, evidence_from_frame, room_sequence
from gem_occ_ros.errors import InputError
from gem_occ_ros.labels import STATE_OCCUPIED
from gem_occ_ros.mapper import Mapper
from gem_occ_ros.types import LocalEvidence, Observation, ObservationGroup

from .core_flat import FLAT


class DepthLabelPredictor:
    """Evidence straight from the observation's depth and label image (what oracle mode does, minus filters)."""

    def predict(self, obs: Observation) -> LocalEvidence:
        f = Frame(obs.K, obs.T_world_cam, obs.depth, obs.semantic, obs.stamp)
        return evidence_from_frame(f)


def _obs(f: Frame) -> Observation:
    h, w = f.depth.shape
    return Observation(
        stamp=f.stamp, rgb=np.zeros((h, w, 3), np.uint8), K=f.K, T_world_cam=f.T, depth=f.depth, semantic=f.labels
    )


def test_integrate_through_predictor(room_frames):
    m = Mapper(FLAT(), predictor=DepthLabelPredictor())
    st = m.integrate(_obs(room_frames[0]))
    assert st.inserted > 0 and st.num_gaussians == m.num_gaussians > 0
    assert {"evidence", "free_space", "match_fuse", "maintenance", "predictor", "total"} <= set(st.ms)
    st = m.integrate(_obs(room_frames[1]))
    assert st.matched > 0
    s = m.stats()
    assert s["frames"] == 2 and s["memory_bytes"] == m.memory_bytes() > 0


def test_default_predictor_is_built_from_config(room_frames):
    m = Mapper(FLAT())
    m.integrate(_obs(room_frames[0]))
    assert m.num_gaussians > 0 and m.predictor.mode == "oracle"


def test_bad_observation_changes_nothing(room_frames):
    m = Mapper(FLAT(), predictor=DepthLabelPredictor())
    m.integrate(_obs(room_frames[0]))
    before = (m.num_gaussians, m.frames, m.memory.store.logodds.copy())
    bad = _obs(room_frames[1])
    bad.T_world_cam = np.full((4, 4), np.nan)
    good = _obs(room_frames[2])
    with pytest.raises(InputError, match="T_world_cam"):
        m.integrate(ObservationGroup([good, bad]))
    with pytest.raises(InputError):
        m.integrate_evidence(
            [LocalEvidence(np.ones((2, 2)), np.ones((2, 2, 3)), np.ones((2, 2)), np.ones((2, 2)), np.eye(3), np.eye(4))]
        )
    assert (m.num_gaussians, m.frames) == before[:2]
    np.testing.assert_array_equal(m.memory.store.logodds, before[2])


def test_group_is_one_observation(room_frames):
    m = Mapper(FLAT(), predictor=DepthLabelPredictor())
    st = m.integrate(ObservationGroup([_obs(room_frames[0]), _obs(room_frames[6])]))
    assert m.frames == 1 and st.evidence == 2 * room_frames[0].depth.size


def test_reset(room_frames):
    m = Mapper(FLAT(), predictor=DepthLabelPredictor())
    m.integrate(_obs(room_frames[0]))
    m.reset()
    assert m.num_gaussians == 0 and m.frames == 0 and len(m.memory.free) == 0
    assert (m.query(np.zeros((3, 3))).state == 0).all()


def test_query_while_integrating_from_another_thread(room_frames):
    m = Mapper(FLAT(), predictor=DepthLabelPredictor())
    errors: list[Exception] = []

    def run():
        try:
            for f in room_frames[:6]:
                m.integrate(_obs(f))
        except Exception as exc:  # pragma: no cover - reported below
            errors.append(exc)

    t = threading.Thread(target=run)
    t.start()
    while t.is_alive():
        m.query(np.random.default_rng(0).uniform(0, 4, (500, 3)))
    t.join()
    assert not errors and m.frames == 6


def test_rigid_transform_of_scene_changes_only_the_frame(scene):
    # 90 degrees about z plus a shift by whole cells of every grid: the map must move with the scene.
    G = np.eye(4)
    G[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    G[:3, 3] = (1.2, -2.4, 0.6)
    frames = room_sequence(scene, n_frames=8, width=160, height=120)
    moved = scene.transformed(G)
    a, b = Mapper(FLAT()), Mapper(FLAT())
    for f in frames:
        a.integrate_evidence([evidence_from_frame(f)])
        T = G @ f.T
        depth, labels = moved.render(f.K, T, 160, 120)
        b.integrate_evidence([evidence_from_frame(Frame(f.K, T, depth, labels, f.stamp))])
    assert abs(a.num_gaussians - b.num_gaussians) <= 0.01 * a.num_gaussians
    pts = np.random.default_rng(0).uniform(scene.lo, scene.hi, (20000, 3))
    ra, rb = a.query(pts), b.query(pts @ G[:3, :3].T + G[:3, 3])
    assert (ra.state == rb.state).mean() > 0.99
    occ = (ra.state == STATE_OCCUPIED) & (rb.state == STATE_OCCUPIED)
    assert (ra.label[occ] == rb.label[occ]).mean() > 0.99
    assert np.abs(ra.p_occ - rb.p_occ).mean() < 0.01


def test_cached_precisions_match_the_covariances(room_frames):
    # The store keeps inverse covariances between frames and refreshes only touched rows (fusion, insert,
    # merge, removal): after integrating and maintaining they must equal a full recomputation, bit for bit.
    from gem_occ_ros.core.gaussian_math import precisions

    m = Mapper(FLAT(), predictor=None)
    for f in room_frames[:6]:
        m.integrate_evidence(evidence_from_frame(f))
    m.maintain()
    np.testing.assert_array_equal(m.memory.store.prec, precisions(m.memory.store.cov))
