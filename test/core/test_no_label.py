"""Geometry without labels: its own state through evidence, fusion, merge, prune, query and map files."""

from __future__ import annotations

import numpy as np
import pytest

from gem_occ_ros.config import MapperConfig
from gem_occ_ros.core.config import CoreConfig
from gem_occ_ros.core.fusion import fuse_evidence
from gem_occ_ros.core.maintenance import maintain, prune_mask
from gem_occ_ros.core.persistence import read_map_file
from gem_occ_ros.core.query import query_box, query_points
from gem_occ_ros.core.store import GaussianStore
from gem_occ_ros.data.box_room import BoxRoom
from gem_occ_ros.hierarchy.config import HierarchyConfig
from gem_occ_ros.labels import IGNORE, NUM_CLASSES, STATE_OCCUPIED, WALL
from gem_occ_ros.mapper import Mapper, load_map
from gem_occ_ros.types import Observation

from .conftest import batch, iso, one_hot

ROOM = BoxRoom(width=160, height=120)
N_POSES = 90  # 4 degrees between frames: each surface is seen by several frames in a row
FRAMES = 12
UNIFORM = np.full(NUM_CLASSES, 1.0 / NUM_CLASSES, dtype=np.float32)
NO_LABEL = np.zeros(NUM_CLASSES, dtype=np.float32)


def _frames(semantic: str, *, seed: int = 0) -> list[Observation]:
    """The room's first frames with no semantic image, its true labels, or labels drawn at random per pixel."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(FRAMES):
        o = ROOM.observation(i, N_POSES)
        if semantic == "none":
            o.semantic = None
        elif semantic == "random":
            o.semantic = rng.integers(1, NUM_CLASSES + 1, o.semantic.shape).astype(np.uint8)
        out.append(o)
    return out


def _map(frames: list[Observation], *, hierarchical: bool = False, prune_entropy: float | None = None) -> Mapper:
    cfg = MapperConfig(hierarchy=HierarchyConfig(enabled=hierarchical))
    if prune_entropy is not None:
        cfg.mapper.prune_entropy = prune_entropy
    m = Mapper(cfg)
    for o in frames:
        m.integrate(o)
    return m


@pytest.fixture(scope="module")
def unlabelled_map() -> Mapper:
    return _map(_frames("none"))


def _probes() -> np.ndarray:
    # Surface points of a frame in the middle of the run: seen by the frames before and after it.
    return ROOM.seen_surface(FRAMES // 2, N_POSES, stride=6)[0]


def test_geometry_seen_without_labels_survives_maintenance(unlabelled_map):
    m = unlabelled_map
    assert m.frames == FRAMES
    store = m.memory.store
    # Maintenance ran (every 5 frames) over Gaussians seen many times, none of them labelled.
    assert store.count.max() >= 5 and np.all(store.prob == 0.0)
    r = m.query(_probes())
    occ = r.state == STATE_OCCUPIED
    assert occ.mean() > 0.9, f"only {occ.mean():.2f} of the seen surface is OCCUPIED"
    # Occupied with an unknown label: the label convention's 255, with no label probability.
    assert np.all(r.label[occ] == IGNORE) and np.all(r.label_prob[occ] == 0.0)
    assert np.all(r.label[~occ] == 0)


def test_labels_that_flip_at_random_are_still_pruned():
    # Per-pixel random labels fused over a dozen frames reach a normalized entropy of about 0.9 here (a few
    # pixels per Gaussian per frame, decay 0.98), below the default 0.95: a threshold of 0.8 lets the rule act.
    labelled = _map(_frames("true"), prune_entropy=0.8)
    flipping = _map(_frames("random"), prune_entropy=0.8)
    seen_often = [int((m.memory.store.count >= 5).sum()) for m in (labelled, flipping)]
    assert seen_often[1] < 0.5 * seen_often[0], f"Gaussians seen 5 times or more (true, random labels): {seen_often}"
    assert (labelled.query(_probes()).state == STATE_OCCUPIED).mean() > 0.9


def test_entropy_rule_counts_labelled_observations_only():
    cfg = CoreConfig()
    s = GaussianStore(cfg.hash_cell)
    s.append(
        mu=np.arange(15, dtype=float).reshape(5, 3),
        logodds=[2.0] * 5,
        # Uniform and labelled; never labelled; uniform over a fifth / a half of the weight; one label.
        prob=np.stack([UNIFORM, NO_LABEL, 0.2 * UNIFORM, 0.5 * UNIFORM, one_hot(WALL, 0.9)]),
        count=[10, 100, 10, 10, 10],
    )
    np.testing.assert_array_equal(prune_mask(s, np.arange(5), cfg), [True, False, False, True, False])
    # 1.0 switches the rule off, though a uniform row's normalized entropy is not below 1.0 in floating point.
    off = CoreConfig(prune_entropy=1.0)
    assert not prune_mask(s, np.arange(5), off).any()


def test_unlabelled_evidence_adds_weight_but_no_class_mass():
    cfg = CoreConfig(decay=0.5, hash_cell=2.0, match_radius=0.5, tau_m=1000.0, max_sigma=0.5)
    s = GaussianStore(cfg.hash_cell)
    s.append(mu=np.zeros((1, 3)), cov=iso(0.02)[None], weight=[2.0], logodds=[1.0], prob=one_hot(3, 0.9)[None])
    fuse_evidence(s, batch([[0.01, 0, 0]], [iso(0.02)], [NO_LABEL], [0.5]), cfg)
    # w' = 0.5 * 2 + 0.5 = 1.5, of which the prior's 1.0 is labelled: the class distribution is unchanged.
    assert s.weight[0] == pytest.approx(1.5)
    assert s.prob[0].sum() == pytest.approx(1.0 / 1.5, rel=1e-6)
    np.testing.assert_allclose(s.prob[0] / s.prob[0].sum(), one_hot(3, 0.9), rtol=1e-6)
    assert s.logodds[0] == pytest.approx(1.0 + 0.5 * cfg.dl_occ)
    # A label now mixes with the labelled weight only (0.5 * 1.0), not with all of w (0.5 * 1.5).
    fuse_evidence(s, batch([[0.0, 0, 0]], [iso(0.02)], [one_hot(5)], [0.5]), cfg)
    expect = (0.5 * one_hot(3, 0.9) + 0.5 * one_hot(5)) / 1.0
    np.testing.assert_allclose(s.prob[0] / s.prob[0].sum(), expect, rtol=1e-5)
    assert s.prob[0].sum() == pytest.approx(1.0 / 1.25, rel=1e-5)


def test_new_gaussians_from_unlabelled_evidence_have_no_label():
    cfg = CoreConfig()
    s = GaussianStore(cfg.hash_cell)
    fuse_evidence(s, batch([[0.0, 0, 0], [0.005, 0, 0], [1.0, 0, 0]], [iso(0.02)] * 3, [NO_LABEL] * 3, [0.3] * 3), cfg)
    assert s.n == 2 and np.all(s.prob == 0.0)


def test_a_label_merges_into_geometry_without_one():
    cfg = CoreConfig()
    s = GaussianStore(cfg.hash_cell)
    s.append(
        mu=np.array([[0.0, 0, 0], [0.01, 0, 0]]),
        cov=np.stack([iso(0.01), iso(0.01)]),
        weight=[1.0, 3.0],
        logodds=[1.0, 2.0],
        prob=np.stack([one_hot(3, 0.9), NO_LABEL]),
    )
    assert maintain(s, cfg).merged == 1 and s.n == 1
    np.testing.assert_allclose(s.prob[0] / s.prob[0].sum(), one_hot(3, 0.9), rtol=1e-6)
    assert s.prob[0].sum() == pytest.approx(0.25, rel=1e-6)


def test_query_answers_an_unknown_label_only_where_no_label_reaches():
    cfg = CoreConfig()
    s = GaussianStore(cfg.hash_cell)
    s.append(
        mu=np.array([[0.0, 0, 0], [0.5, 0, 0], [0.52, 0, 0]]),
        cov=np.stack([iso(0.02)] * 3),
        logodds=[2.0] * 3,
        prob=np.stack([NO_LABEL, NO_LABEL, one_hot(WALL, 0.9)]),
    )
    r = query_points(s, None, np.array([[0.0, 0, 0], [0.52, 0, 0]]), cfg)
    assert r.state.tolist() == [STATE_OCCUPIED, STATE_OCCUPIED]
    assert r.label.tolist() == [IGNORE, WALL]
    assert r.label_prob[0] == 0.0
    # The unlabelled neighbour's share of the weight counts for no class.
    assert 0.0 < r.label_prob[1] < 0.9
    # A coarse cell (evaluated on 5 cm sub-cells, one of them centred on the unlabelled Gaussian).
    lo = np.full(3, -0.025)
    shape, b = query_box(s, None, lo, lo + 0.2, 0.2, cfg)
    assert shape == (1, 1, 1) and b.state[0] == STATE_OCCUPIED and b.label[0] == IGNORE and b.label_prob[0] == 0.0


def test_unlabelled_map_round_trips_as_version_3(unlabelled_map, tmp_path):
    path = tmp_path / "m.gemocc"
    unlabelled_map.save(path)
    head, _ = read_map_file(path)
    assert head["version"] == 3
    back = load_map(path)
    pts = _probes()
    a, b = unlabelled_map.query(pts), back.query(pts)
    for k in ("state", "label", "p_occ", "label_prob"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    assert (b.label == IGNORE).mean() > 0.9
