"""The predictor's commands end to end on a tiny sequence: train, eval, bench."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gem_occ_ros.cli import main as cli
from gem_occ_ros.predictor.dataset import load_sequences, synthetic_frames
from gem_occ_ros.types import Observation


@pytest.fixture(scope="module")
def sequence(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from gem_occ_ros.data.sequence import SequenceWriter

    root = tmp_path_factory.mktemp("seqs")
    fr = synthetic_frames(8, size=(64, 48), seed=3)
    K = np.array([[fr.fx_norm[0] * 64, 0, 31.5], [0, fr.fx_norm[0] * 64, 23.5], [0, 0, 1]])
    with SequenceWriter(root / "seq_a", kind="perspective", scene_id="synthetic") as w:
        for i in range(len(fr)):
            w.add(Observation(i * 0.1, fr.rgb[i], K, np.eye(4), depth=fr.depth[i], semantic=fr.semantic[i]))
    return root


def test_loader_reads_sequences(sequence: Path) -> None:
    fs = load_sequences([sequence], size=(32, 24))
    assert len(fs) == 8 and fs.size == (32, 24)
    assert fs.rgb.dtype == np.uint8 and fs.depth.shape == (8, 24, 32)
    np.testing.assert_allclose(fs.fx_norm, fs.fx_norm[0])


def test_train_eval_bench_commands(sequence: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    weights = tmp_path / "w.pt"
    argv = ["train", "--data", str(sequence), "--out", str(weights), "--size", "64x48", "--epochs", "1"]
    assert cli([*argv, "--batch-size", "4", "--no-progress"]) == 0
    assert weights.is_file() and (tmp_path / "w.pt.ckpt").is_file()
    out = tmp_path / "eval.json"
    assert cli(["eval", "predictor", "--data", str(sequence), "--weights", str(weights), "--json", str(out)]) == 0
    s = json.loads(out.read_text())
    assert s["frames"] == 8 and 0 <= s["delta1"] <= 1 and 0 <= s["miou"] <= 1
    assert "depth AbsRel" in capsys.readouterr().out
    bench = tmp_path / "bench.json"
    argv = ["bench", "predictor", "--weights", str(weights), "--frames", "2", "--warmup", "0", "--sizes", "64x48"]
    assert cli([*argv, "--threads", "1", "--json", str(bench)]) == 0
    rows = json.loads(bench.read_text())["rows"]
    assert {r["mode"] for r in rows} == {"rgbd", "rgb"} and all(r["median_ms"] > 0 for r in rows)


def test_train_rejects_missing_data(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert cli(["train", "--data", str(tmp_path / "none"), "--out", str(tmp_path / "w.pt")]) == 2
    assert "none" in capsys.readouterr().err
