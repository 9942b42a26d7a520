"""Oracle mode reproduces the observation's depth and labels."""

from __future__ import annotations

import numpy as np
import pytest

from gem_occ_ros.errors import ConfigError, InputError
from gem_occ_ros.labels import NUM_CLASSES
from gem_occ_ros.predictor import LocalPredictor, OraclePredictor, PredictorConfig, get_predictor
from gem_occ_ros.types import Observation


def _obs(h: int = 12, w: int = 16, *, semantic: bool = True, seed: int = 0) -> Observation:
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.5, 4.0, (h, w)).astype(np.float32)
    depth[0, 0] = 0.0
    depth[1, 1] = np.nan
    depth[2, 2] = np.inf
    sem = rng.integers(0, NUM_CLASSES + 1, (h, w)).astype(np.uint8)
    sem[3, 3] = 255
    K = np.array([[20.0, 0, w / 2], [0, 20.0, h / 2], [0, 0, 1]])
    return Observation(
        stamp=1.5,
        rgb=rng.integers(0, 256, (h, w, 3)).astype(np.uint8),
        K=K,
        T_world_cam=np.eye(4),
        depth=depth,
        semantic=sem if semantic else None,
    )


def test_oracle_reproduces_depth_and_labels() -> None:
    obs = _obs()
    pred = get_predictor(PredictorConfig(mode="oracle"))
    assert isinstance(pred, LocalPredictor) and isinstance(pred, OraclePredictor)
    ev = pred.predict(obs)
    h, w = obs.shape
    finite = np.isfinite(obs.depth) & (obs.depth > 0)
    np.testing.assert_array_equal(ev.valid, finite)
    np.testing.assert_array_equal(ev.depth[finite], obs.depth[finite])
    assert np.all(ev.depth[~finite] == 0)
    assert ev.sem_prob.shape == (h, w, NUM_CLASSES) and ev.sem_prob.dtype == np.float32
    labelled = (obs.semantic >= 1) & (obs.semantic <= NUM_CLASSES)
    np.testing.assert_allclose(ev.sem_prob.sum(-1)[labelled], 1.0, atol=1e-5)
    np.testing.assert_array_equal(ev.sem_prob.argmax(-1)[labelled] + 1, obs.semantic[labelled])
    np.testing.assert_allclose(ev.sem_prob[labelled].max(-1), 0.9, atol=1e-6)
    # Labels 0 and 255 carry no label: an all-zero row, not a uniform guess.
    assert np.all(ev.sem_prob[~labelled] == 0.0)
    assert np.all(ev.confidence[labelled] == 1.0) and np.all(ev.confidence[~labelled] == np.float32(0.3))
    assert ev.depth_sigma is None and ev.stamp == 1.5
    np.testing.assert_array_equal(ev.K, obs.K)


def test_oracle_without_semantic_is_unlabelled_low_confidence() -> None:
    cfg = PredictorConfig(mode="oracle", unlabelled_confidence=0.2, label_confidence=0.5)
    ev = get_predictor(cfg).predict(_obs(semantic=False))
    assert ev.sem_prob.shape == (12, 16, NUM_CLASSES) and np.all(ev.sem_prob == 0.0)
    assert np.all(ev.confidence == np.float32(0.2))


def test_oracle_needs_depth() -> None:
    obs = _obs()
    obs.depth = None
    with pytest.raises(InputError, match="depth"):
        get_predictor(PredictorConfig()).predict(obs)


def test_config_rejects_label_confidence_below_uniform() -> None:
    with pytest.raises(ConfigError, match="label_confidence"):
        PredictorConfig.from_dict({"label_confidence": 0.05})
    with pytest.raises(ConfigError, match="min_depth"):
        PredictorConfig.from_dict({"min_depth": 5.0, "max_depth": 4.0})
