"""gem-occ to-bag / replay: HIOcc sequence -> bag -> the node's pipeline offline; deterministic, storage-agnostic."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from bag_synth import make_frames, make_pano

from gem_occ_ros.cli import main as cli
from gem_occ_ros.data.grid import GridSpec, SceneGT
from gem_occ_ros.data.sequence import SequenceWriter


def _sequence(path: Path, *, n: int = 8, pano: bool = False, size: int = 2) -> Path:
    """A sequence looking at a wall (label 3) 2 m ahead along +z, with scene GT."""
    steps = make_pano(n, cameras=2, prefix="cam") if pano else make_frames(n, h=24 * size, w=32 * size)
    with SequenceWriter(path, kind="panoramic" if pano else "perspective", scene_id="wall") as w:
        for s in steps:
            w.add(s)
        grid = GridSpec.make((-2.05, -1.55, -0.05), 0.1, (50, 30, 30))  # voxel centres on multiples of 0.1 m
        labels = np.full(grid.shape, 255, np.uint8)
        labels[:, :, :20] = 0  # free in front of the wall
        labels[:, :, 20] = 3  # the wall at 2 m
        w.set_scene_gt(SceneGT(labels, grid, np.zeros(grid.shape, np.uint16)))
    return path


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def seq(tmp_path_factory) -> Path:
    return _sequence(tmp_path_factory.mktemp("seq") / "wall")


def test_to_bag_and_replay_identical_across_storages_and_runs(tmp_path, seq, capsys):
    assert cli(["to-bag", str(seq), str(tmp_path / "m"), "--storage", "mcap", "--no-progress"]) == 0
    assert "8 frames" in capsys.readouterr().out
    assert cli(["to-bag", str(seq), str(tmp_path / "s"), "--storage", "sqlite3", "--depth-encoding", "16UC1"]) == 0
    digests = []
    for bag, out in (("m", "r1"), ("m", "r2"), ("s", "r3")):
        code = cli(["replay", str(tmp_path / bag), "--out", str(tmp_path / out), "--no-progress", "--gt", str(seq)])
        assert code == 0
        digests.append(_digest(tmp_path / out / "map.gemocc"))
    assert digests[0] == digests[1] == digests[2]
    summary = json.loads((tmp_path / "r1" / "summary.json").read_text())
    assert summary["kind"] == "rosbag2" and summary["frames"] == 8 and summary["dropped"] == 0
    assert summary["gaussians"] > 0 and summary["mb"] > 0 and summary["hz"] > 0
    assert summary["input_hz"] == pytest.approx(10.0, rel=1e-3)
    assert summary["metrics"]["iou"] > 0.3 and "wall" in summary["metrics"]["per_class"]


def test_replay_sequence_folder_same_path_as_bag(tmp_path, seq):
    assert cli(["to-bag", str(seq), str(tmp_path / "m"), "--no-progress"]) == 0
    assert cli(["replay", str(tmp_path / "m"), "--out", str(tmp_path / "a"), "--no-progress"]) == 0
    assert cli(["replay", str(seq), "--out", str(tmp_path / "b"), "--no-progress"]) == 0
    # The sequence becomes the same messages in memory: the same map as through the bag.
    assert _digest(tmp_path / "a" / "map.gemocc") == _digest(tmp_path / "b" / "map.gemocc")
    summary = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert summary["kind"] == "hiocc" and summary["metrics"]["miou"] > 0
    assert json.loads((tmp_path / "a" / "summary.json").read_text())["metrics"] is None  # no --gt for a bag


def test_pano_bag_cameras_found_in_the_bag(tmp_path, capsys):
    seq = _sequence(tmp_path / "pano", n=3, pano=True)
    assert cli(["to-bag", str(seq), str(tmp_path / "bag"), "--no-progress"]) == 0
    assert cli(["replay", str(tmp_path / "bag"), "--out", str(tmp_path / "r"), "--no-progress"]) == 0
    assert "using ['cam0', 'cam1'] found in it" in capsys.readouterr().err
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["frames"] == 3 and summary["dropped"] == 0


def test_replay_truncated_bag_keeps_the_map_and_fails(tmp_path, capsys):
    seq = _sequence(tmp_path / "big", n=24, size=5)  # 3.6 MB: several 1 MB chunks
    assert cli(["to-bag", str(seq), str(tmp_path / "bag"), "--no-progress"]) == 0
    (f,) = (tmp_path / "bag").glob("*.mcap")
    data = f.read_bytes()
    f.write_bytes(data[: int(len(data) * 0.8)])
    code = cli(["replay", str(tmp_path / "bag"), "--out", str(tmp_path / "r"), "--no-progress"])
    assert code == 2
    err = capsys.readouterr().err
    assert "truncated" in err and "was written" in err
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert 0 < summary["frames"] < 24 and "truncated" in summary["error"]
    assert (tmp_path / "r" / "map.gemocc").stat().st_size > 0


def test_replay_bad_inputs_are_one_line_errors(tmp_path, capsys):
    assert cli(["replay", str(tmp_path / "nothing"), "--out", str(tmp_path / "r")]) == 2
    assert "no such sequence" in capsys.readouterr().err
    bag = Path(__file__).parent  # a folder that is neither a bag nor a sequence
    assert cli(["to-bag", str(bag), str(tmp_path / "b")]) == 2
    assert "not a HIOcc sequence" in capsys.readouterr().err
