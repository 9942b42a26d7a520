"""Real-data readers: restricted unpickler, Occ-ScanNet frames, 7-Scenes / 3DMatch / Replica conversion."""

from __future__ import annotations

import itertools
import os
import pickle
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from gem_occ_ros.cli import main as cli_main
from gem_occ_ros.data.render import Renderer, scannet_intrinsics
from gem_occ_ros.data.rgbd import convert, read_7scenes
from gem_occ_ros.data.safe_pickle import load_pickle, read_occscannet_frame
from gem_occ_ros.data.sequence import HIOccSequence
from gem_occ_ros.data.sim import make_scene
from gem_occ_ros.data.targets import TargetSpec, target_grid
from gem_occ_ros.data.trajectory import trajectory
from gem_occ_ros.errors import DataError

SEVEN = "tsdf-fusion-python_7scenes/data"


class _Evil:
    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_restricted_unpickler_refuses_code(tmp_path):
    marker = tmp_path / "pwned"
    p = tmp_path / "evil.pkl"
    p.write_bytes(pickle.dumps({"img": _Evil(str(marker))}))
    with pytest.raises(DataError, match="only numpy arrays"):
        load_pickle(p)
    with pytest.raises(DataError):
        read_occscannet_frame(p)
    assert not marker.exists()
    # Other globals are refused too, even harmless-looking ones.
    with pytest.raises(DataError):
        load_pickle(pickle.dumps(Path("/tmp")))
    with pytest.raises(DataError):
        load_pickle(b"garbage")


@pytest.mark.parametrize("protocol", [2, 4, 5])
def test_restricted_unpickler_loads_numpy_and_containers(protocol):
    data = {
        "a": np.arange(6, dtype=np.float32).reshape(2, 3),
        "b": [1, 2.5, "x", (None, True)],
        "c": {1, 2},
        "d": np.int64(7),
        "e": np.zeros((2, 2), dtype=np.uint8).T,
    }
    out = load_pickle(pickle.dumps(data, protocol=protocol))
    assert np.array_equal(out["a"], data["a"]) and out["a"].dtype == np.float32
    assert out["b"] == data["b"] and out["c"] == {1, 2} and out["d"] == 7
    assert np.array_equal(out["e"], data["e"])


def test_occscannet_frame_and_transpose_detection(tmp_path):
    """A synthetic Occ-ScanNet frame from the simulator, stored in EmbodiedOcc's (1, 0, 2) order."""
    scene = make_scene("room", 1)
    T = trajectory(scene, 5, 1)[2]
    K = scannet_intrinsics(160, 120)
    r = Renderer(scene, shadows=False).render(K, T, 160, 120)
    grid = target_grid(T, TargetSpec((60, 60, 36), 0.08, ahead=2.1, below=1.7))
    labels = scene.voxelize(grid=grid).labels
    labels[labels == 255] = 0
    Image.fromarray(r.rgb).save(tmp_path / "00000_color.jpg")
    Image.fromarray((r.depth * 1000).astype(np.uint16)).save(tmp_path / "00000_depth.png")
    data = {
        "img": "00000_color.jpg",
        "depth_gt": "00000_depth.png",
        "cam_pose": T,
        "intrinsic": np.pad(K, ((0, 1), (0, 1))),
        "voxel_origin": np.asarray(grid.origin),
        "target_1_4": np.transpose(labels, (1, 0, 2)).copy(),
    }
    (tmp_path / "00000.pkl").write_bytes(pickle.dumps(data))
    f = read_occscannet_frame(tmp_path / "00000.pkl", transpose="auto")
    assert f.transposed and np.array_equal(f.target.labels(), labels)
    assert f.rgb.shape == (120, 160, 3) and np.allclose(f.K, K) and np.allclose(f.depth, r.depth, atol=1e-3)
    assert not read_occscannet_frame(tmp_path / "00000.pkl").transposed
    out = tmp_path / "seq"
    assert cli_main(["convert", "occscannet", str(tmp_path), str(out), "--transpose", "auto"]) == 0
    seq = HIOccSequence.open(out)
    assert np.array_equal(seq[0].target.labels(), labels)


def _overlap(a, b, stride=8):
    """Median and 5 cm inlier fraction of frame a's depth points re-projected into frame b."""
    v, u = np.mgrid[0 : a.depth.shape[0] : stride, 0 : a.depth.shape[1] : stride]
    z = a.depth[v, u]
    ok = z > 0
    pc = np.stack([(u[ok] - a.K[0, 2]) / a.K[0, 0] * z[ok], (v[ok] - a.K[1, 2]) / a.K[1, 1] * z[ok], z[ok]], 1)
    pw = pc @ a.T_world_cam[:3, :3].T + a.T_world_cam[:3, 3]
    Tb = np.linalg.inv(b.T_world_cam)
    pb = pw @ Tb[:3, :3].T + Tb[:3, 3]
    ub = np.round(b.K[0, 0] * pb[:, 0] / pb[:, 2] + b.K[0, 2]).astype(int)
    vb = np.round(b.K[1, 1] * pb[:, 1] / pb[:, 2] + b.K[1, 2]).astype(int)
    inside = (ub >= 0) & (ub < b.depth.shape[1]) & (vb >= 0) & (vb < b.depth.shape[0]) & (pb[:, 2] > 0)
    db = b.depth[vb[inside], ub[inside]]
    diff = np.abs(db - pb[inside, 2])[db > 0]
    return float(np.median(diff)), float(np.mean(diff < 0.05))


def test_7scenes_frames_load_with_correct_intrinsics_and_poses(realdata, tmp_path):
    src = realdata / SEVEN
    if not src.is_dir():
        pytest.skip(f"{src} is absent")
    out = tmp_path / "7s"
    assert cli_main(["convert", "7scenes", str(src), str(out), "--limit", "6"]) == 0
    seq = HIOccSequence.open(out)
    assert len(seq) == 6 and seq.meta["source"] == "7scenes"
    K = np.loadtxt(src / "camera-intrinsics.txt")
    frames = [vp.observation for vp in seq]
    for i, o in enumerate(frames):
        assert np.allclose(o.K, K) and np.isclose(o.K[0, 0], 585.0)
        # 7-Scenes rotations are off SO(3) by ~1e-4 (KinectFusion); the reader projects them back.
        assert np.allclose(o.T_world_cam, np.loadtxt(src / f"frame-{i:06d}.pose.txt"), atol=1e-3)
        raw = np.asarray(Image.open(src / f"frame-{i:06d}.depth.png")).astype(np.int64)
        ok = (raw > 0) & (raw < 65535)
        assert np.allclose(o.depth[ok], raw[ok] / 1000.0, atol=1e-6) and np.all(o.depth[~ok] == 0)
    for a, b in itertools.pairwise(frames):
        med, inl = _overlap(a, b)
        assert med < 0.03 and inl > 0.8, (med, inl)
    # 65535 markers exist somewhere in the data set and are treated as invalid.
    many = list(read_7scenes(src, stride=10, limit=19))
    assert all(float(o.depth.max()) < 10.0 for o in many)


def test_3dmatch_and_replica_conversion(realdata, tmp_path):
    base = realdata / "nvblox_testdata/nvblox/tests/data"
    if not base.is_dir():
        pytest.skip(f"{base} is absent")
    n = convert("3dmatch", base / "3dmatch", tmp_path / "m")
    assert n == 5
    o = HIOccSequence.open(tmp_path / "m")[0].observation
    assert np.isclose(o.K[0, 0], 570.342205) and o.rgb.shape == (480, 640, 3)
    n = convert("replica", base / "replica/office0", tmp_path / "r")
    assert n == 4
    seq = HIOccSequence.open(tmp_path / "r")
    a, b = seq[0].observation, seq[1].observation
    assert a.rgb.shape == (680, 1200, 3) and np.isclose(a.K[0, 2], 599.5)
    traj = np.loadtxt(base / "replica/office0/traj.txt")
    assert np.allclose(a.T_world_cam, traj[0].reshape(4, 4), atol=1e-6)
    assert 0.2 < np.median(a.depth[a.depth > 0]) < 6.0  # metres after the 6553.5 scale
    med, inl = _overlap(a, b, stride=16)
    assert med < 0.03 and inl > 0.8, (med, inl)
    with pytest.raises(DataError):
        convert("replica", base / "3dmatch", tmp_path / "x")
