"""Network modes: output shapes and ranges, mode semantics, weights-file errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from gem_occ_ros.errors import WeightsError
from gem_occ_ros.labels import NUM_CLASSES
from gem_occ_ros.predictor import PredictorConfig, get_predictor
from gem_occ_ros.predictor.network import NUM_OUT, LocalNet, NetSpec
from gem_occ_ros.predictor.weights import VERSION, load_weights, save_weights
from gem_occ_ros.types import Observation


def _obs(w: int = 80, h: int = 60, *, depth: bool = True, semantic: bool = False) -> Observation:
    rng = np.random.default_rng(1)
    d = np.full((h, w), 2.0, np.float32)
    d[:, w // 2 :] = 3.0  # one depth edge down the middle
    d[5, 5] = 0.0
    return Observation(
        stamp=2.0,
        rgb=rng.integers(0, 256, (h, w, 3), dtype=np.uint8),
        K=np.array([[60.0, 0, w / 2], [0, 60.0, h / 2], [0, 0, 1]]),
        T_world_cam=np.eye(4),
        depth=d if depth else None,
        semantic=rng.integers(0, NUM_CLASSES + 1, (h, w)).astype(np.uint8) if semantic else None,
    )


def test_network_output_shape() -> None:
    net = LocalNet(NetSpec(widths=(8, 12, 16, 24, 32), depths=(0, 1, 1, 0), dec_widths=(24, 16, 16))).eval()
    with torch.inference_mode():
        y = net(torch.rand(2, 3, 50, 70) * 255)
    assert y.shape == (2, NUM_OUT, 13, 18)


@pytest.mark.parametrize("mode", ["rgbd", "rgb"])
def test_shapes_and_ranges(mode: str, tiny_weights: Path) -> None:
    pred = get_predictor(PredictorConfig(mode=mode, weights=str(tiny_weights), num_threads=1))
    obs = _obs()
    ev = pred.predict(obs)
    h, w = obs.shape
    assert ev.depth.shape == (h, w) and ev.depth.dtype == np.float32
    assert ev.sem_prob.shape == (h, w, NUM_CLASSES) and ev.sem_prob.dtype == np.float32
    np.testing.assert_allclose(ev.sem_prob.sum(-1), 1.0, atol=1e-4)
    assert ev.sem_prob.min() >= 0
    assert ev.confidence.shape == (h, w) and ev.confidence.min() >= 0 and ev.confidence.max() <= 1
    assert ev.valid.shape == (h, w) and ev.valid.dtype == bool
    assert np.all(ev.depth[~ev.valid] == 0) and np.all(ev.depth[ev.valid] > 0)
    np.testing.assert_array_equal(ev.K, obs.K)
    if mode == "rgbd":
        assert ev.depth_sigma is None
        # Sensor depth kept where valid; the edge columns and the hole are dropped.
        np.testing.assert_array_equal(ev.depth[ev.valid], obs.depth[ev.valid])
        assert not ev.valid[:, w // 2 - 1 : w // 2 + 1].any() and not ev.valid[5, 5]
        assert ev.valid[10:20, 10:20].all()
    else:
        assert ev.depth_sigma is not None and ev.depth_sigma.shape == (h, w)
        assert np.all(ev.depth_sigma[ev.valid] > 0)


def test_rgbd_without_depth_falls_back_to_network_depth(tiny_weights: Path) -> None:
    pred = get_predictor(PredictorConfig(mode="rgbd", weights=str(tiny_weights), num_threads=1))
    ev = pred.predict(_obs(depth=False))
    assert ev.depth_sigma is not None


def test_given_semantic_replaces_network(tiny_weights: Path) -> None:
    pred = get_predictor(PredictorConfig(mode="rgbd", weights=str(tiny_weights), num_threads=1))
    obs = _obs(semantic=True)
    ev = pred.predict(obs)
    lab = (obs.semantic >= 1) & (obs.semantic <= NUM_CLASSES)
    np.testing.assert_array_equal(ev.sem_prob.argmax(-1)[lab] + 1, obs.semantic[lab])


def test_focal_rescales_depth(tiny_weights: Path) -> None:
    pred = get_predictor(PredictorConfig(mode="rgb", weights=str(tiny_weights), num_threads=1))
    obs = _obs(depth=False)
    a = pred.infer(obs).depth
    obs.K = obs.K.copy()
    obs.K[0, 0] *= 2
    np.testing.assert_allclose(pred.infer(obs).depth, 2 * a, rtol=1e-5)


def test_missing_weights_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.pt"
    with pytest.raises(WeightsError, match=r"nope\.pt"):
        get_predictor(PredictorConfig(mode="rgbd", weights=str(path)))


def test_garbage_weights_file(tmp_path: Path) -> None:
    path = tmp_path / "garbage.pt"
    path.write_bytes(b"not a torch file")
    with pytest.raises(WeightsError, match=r"garbage\.pt"):
        get_predictor(PredictorConfig(mode="rgb", weights=str(path)))


def test_wrong_version(tmp_path: Path, tiny_weights: Path) -> None:
    blob = torch.load(tiny_weights, weights_only=True)
    blob["version"] = VERSION + 1
    path = tmp_path / "future.pt"
    torch.save(blob, path)
    with pytest.raises(WeightsError, match=r"future\.pt.*version"):
        get_predictor(PredictorConfig(mode="rgbd", weights=str(path)))


def test_wrong_shapes(tmp_path: Path, tiny_weights: Path) -> None:
    blob = torch.load(tiny_weights, weights_only=True)
    blob["spec"]["widths"] = [8, 12, 16, 24, 40]  # declares a wider last stage than the tensors have
    path = tmp_path / "shapes.pt"
    torch.save(blob, path)
    with pytest.raises(WeightsError, match=r"shapes\.pt.*do not fit"):
        get_predictor(PredictorConfig(mode="rgbd", weights=str(path)))


def test_missing_input_size(tmp_path: Path) -> None:
    path = save_weights(tmp_path / "nometa.pt", LocalNet(NetSpec(widths=(8, 8, 8, 8, 8))), meta={})
    with pytest.raises(WeightsError, match=r"nometa\.pt.*input_size"):
        get_predictor(PredictorConfig(mode="rgbd", weights=str(path)))


def test_metadata_is_stored_as_plain_values(tmp_path: Path) -> None:
    meta = {"input_size": [64, 48], "torch": torch.__version__, "path": tmp_path}
    path = save_weights(tmp_path / "m.pt", LocalNet(NetSpec(widths=(8, 8, 8, 8, 8))), meta=meta)
    _, got = load_weights(path)
    assert got["torch"] == str(torch.__version__) and got["path"] == str(tmp_path)
