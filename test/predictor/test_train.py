"""The training code learns: a tiny network overfits a few frames; resume reproduces a full run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from gem_occ_ros.predictor.dataset import augment_batch, synthetic_frames
from gem_occ_ros.predictor.losses import class_weights
from gem_occ_ros.predictor.network import NetSpec
from gem_occ_ros.predictor.train import TrainOptions, train
from gem_occ_ros.predictor.weights import load_weights


def test_tiny_network_overfits(tmp_path: Path, tiny_spec: NetSpec) -> None:
    torch.set_num_threads(1)
    frames = synthetic_frames(8, size=(64, 48), seed=0)
    opts = TrainOptions(epochs=60, batch_size=4, lr=1e-2, warmup_steps=5, augment=False, spec=tiny_spec)
    res = train(frames, out=tmp_path / "w.pt", opts=opts, progress=False, meta={"note": "test"})
    first, last = res.history[0], res.history[-1]
    assert last["sem"] < first["sem"] / 4, (first, last)
    assert last["abs_log"] < first["abs_log"] / 4, (first, last)
    _net, meta = load_weights(res.weights)
    assert meta["input_size"] == [64, 48] and meta["note"] == "test"
    assert (res.weights.parent / "w.pt.ckpt").is_file()


def test_resume_matches_uninterrupted(tmp_path: Path, tiny_spec: NetSpec) -> None:
    torch.set_num_threads(1)
    frames = synthetic_frames(8, size=(48, 32), seed=1)
    opts = TrainOptions(epochs=2, batch_size=4, warmup_steps=2, spec=tiny_spec)
    full = train(frames, out=tmp_path / "full.pt", opts=opts, progress=False)
    ckpt = tmp_path / "run.ckpt"
    part = train(frames, out=tmp_path / "run.pt", opts=opts, checkpoint=ckpt, progress=False, stop_after=1)
    assert part.weights is None and torch.load(ckpt, weights_only=True)["epoch"] == 1
    resumed = train(frames, out=tmp_path / "run.pt", opts=opts, checkpoint=ckpt, resume=True, progress=False)
    assert [h["loss"] for h in resumed.history] == [h["loss"] for h in full.history]
    a, _ = load_weights(full.weights)
    b, _ = load_weights(resumed.weights)
    for (k, va), vb in zip(a.state_dict().items(), b.state_dict().values()):
        assert torch.equal(va, vb), k


def test_augmentation_keeps_labels_and_depth_aligned() -> None:
    frames = synthetic_frames(4, size=(64, 48), seed=2)
    rgb, depth, sem = augment_batch(frames, np.arange(4), np.random.default_rng(0), augment=True)
    assert rgb.shape == (4, 3, 48, 64) and depth.shape == sem.shape == (4, 48, 64)
    assert float(rgb.min()) >= 0 and float(rgb.max()) <= 255
    # Nearest sampling: no label is invented by interpolation.
    assert set(np.unique(sem.numpy())) <= set(np.unique(frames.semantic))


def test_class_weights_balance() -> None:
    w = class_weights(np.array([1000, 100, 10, 0, 0, 0, 0, 0, 0, 0, 0]))
    assert w[0] < w[1] < w[2] and np.all(w[3:] == 1.0)
