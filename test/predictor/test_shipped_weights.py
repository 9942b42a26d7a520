"""The shipped weights load and, on two held-out simulator frames, reach the model card's quality."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gem_occ_ros.predictor import PredictorConfig, get_predictor
from gem_occ_ros.predictor.evaluate import evaluate
from gem_occ_ros.predictor.network import NetSpec
from gem_occ_ros.predictor.weights import DEFAULT_WEIGHTS, load_weights

MODEL_CARD = DEFAULT_WEIGHTS.parent / "MODEL_CARD.md"


@pytest.fixture(scope="module")
def shipped():
    net, meta = load_weights(DEFAULT_WEIGHTS)
    return net, meta


@pytest.fixture(scope="module")
def frames():
    from gem_occ_ros.predictor.simdata import test_frames

    return test_frames()


def test_shipped_weights_are_small_and_documented(shipped) -> None:
    net, meta = shipped
    assert DEFAULT_WEIGHTS.stat().st_size < 10e6
    assert net.spec == NetSpec()  # the default architecture is the shipped one
    assert meta["input_size"] == [160, 120]
    assert MODEL_CARD.is_file()
    card = MODEL_CARD.read_text()
    s = meta["heldout_summary"]
    # The card shows the figures recorded in the weights.
    assert f"{s['abs_rel']:.3f}" in card and f"{s['miou']:.3f}" in card
    assert meta["command"].startswith("gem-occ train")


def test_two_heldout_frames_reach_the_card(shipped, frames) -> None:
    _, meta = shipped
    card = meta["heldout_summary"]
    pred = get_predictor(PredictorConfig(mode="rgb", num_threads=1))
    for obs, recorded in zip(frames, meta["test_frames"]):
        got = evaluate(pred, [obs])
        # Same frames, same weights, same code: the recorded figures come back (CPU float tolerance).
        for k in ("abs_rel", "delta1", "pixel_acc"):
            assert math.isclose(got[k], recorded[k], abs_tol=0.03), (k, got[k], recorded[k])
        # And each frame is of the card's quality, with a tolerance for a single frame's spread.
        assert got["abs_rel"] <= card["abs_rel"] + 0.15
        assert got["delta1"] >= card["delta1"] - 0.25
        assert got["pixel_acc"] >= card["pixel_acc"] - 0.2


def test_rgbd_mode_with_shipped_weights(frames) -> None:
    obs = frames[0]
    ev = get_predictor(PredictorConfig(mode="rgbd", num_threads=1)).predict(obs)
    assert ev.depth_sigma is None and ev.valid.mean() > 0.8
    np.testing.assert_array_equal(ev.depth[ev.valid], obs.depth[ev.valid])
    lab = (obs.semantic >= 1) & (obs.semantic <= 11)
    obs.semantic = None
    ev = get_predictor(PredictorConfig(mode="rgbd", num_threads=1)).predict(obs)
    assert ev.sem_prob.shape == (*obs.shape, 11) and lab.any()
