"""A RealSense-style recording made from real 7-Scenes frames, replayed by ``gem-occ replay`` with topic flags.

The bag (``gem_occ_ros.bag.realsense``) holds what a RealSense camera on a robot records: JPEG CompressedImage
colour, 16UC1 millimetre depth, camera_info, and the pose only as a TF chain ``world -> base_link ->
camera_color_optical_frame``. Its replayed map must agree with held-out depth (frames it never integrated) as
well as a map built from the same frames through the Python API.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

import msg_adapters as ma
from gem_occ_ros.bag.reader import BagReader
from gem_occ_ros.bag.realsense import (
    BASE_FRAME,
    CAMERA_INFO_TOPIC,
    COLOR_TOPIC,
    DEPTH_TOPIC,
    OPTICAL_FRAME,
    T_BASE_OPTICAL,
    compressed_format,
    seven_scenes_frames,
    write_realsense_bag,
)
from gem_occ_ros.cli import main as cli
from gem_occ_ros.config import MapperConfig
from gem_occ_ros.data.depth_consistency import DepthConsistency, depth_consistency
from gem_occ_ros.data.rgbd import read_7scenes
from gem_occ_ros.errors import DataError
from gem_occ_ros.mapper import Mapper, load_map
from gem_occ_ros.types import Observation

SEVEN = "tsdf-fusion-python_7scenes/data"
FIRST = 60  # frames 0..59 of the sequence (7-Scenes at 30 Hz: 2 s)
# The RGB-D network predicts the semantics a real robot's map keeps (without a segmenter's labels the oracle
# predictor maps the same geometry with no class).
PARAMS = {"mapper": {"pixel_stride": 2}, "predictor": {"mode": "rgbd"}}
# Floors under the figures measured here: both maps put 5410 of 6000 held-out rays (0.90) within 5 cm of the
# measured depth, median error 2.7 cm, from 5419 Gaussians each; their answers at 200k random points were identical.
MIN_SHARE_WITHIN = 0.8
MAX_MEDIAN_ERROR = 0.04
SHARE_TOLERANCE = 0.02  # replayed vs API map: JPEG decoding and TF composition leave geometry as it is


@pytest.fixture(scope="module")
def seven(realdata: Path) -> Path:
    src = realdata / SEVEN
    if not (src / "camera-intrinsics.txt").exists():
        pytest.skip(f"7-Scenes frames {src} are absent")
    return src


@pytest.fixture(scope="module")
def frames(seven: Path) -> list[Observation]:
    return list(read_7scenes(seven, limit=FIRST))


@pytest.fixture(scope="module")
def bag(seven: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("realsense") / "bag"
    summary = write_realsense_bag(seven_scenes_frames(seven, stride=2, limit=FIRST // 2), out)
    assert summary.frames == FIRST // 2
    return out


def _held_out(frames: list[Observation]) -> list[Observation]:
    return frames[1::10]  # odd frames 1, 11, ..., 51: between integrated ones, never integrated


def test_the_bag_is_laid_out_as_a_realsense_recording(bag, seven):
    with BagReader(bag) as reader:
        topics = {t: i.msgtype for t, i in reader.topics.items()}
        assert topics == {
            COLOR_TOPIC: "sensor_msgs/msg/CompressedImage",
            DEPTH_TOPIC: "sensor_msgs/msg/Image",
            CAMERA_INFO_TOPIC: "sensor_msgs/msg/CameraInfo",
            "/tf": "tf2_msgs/msg/TFMessage",
            "/tf_static": "tf2_msgs/msg/TFMessage",
        }
        first: dict[str, object] = {}
        tf: list[object] = []
        for rec, msg in reader.messages():
            first.setdefault(rec.topic, msg)
            if rec.topic == "/tf":
                tf.append(msg)
    color = first[COLOR_TOPIC]
    assert color.format == "rgb8; jpeg compressed bgr8"
    assert bytes(color.data) == (seven / "frame-000000.color.jpg").read_bytes()  # the camera's own JPEG
    depth = first[DEPTH_TOPIC]
    assert depth.encoding == "16UC1" and (depth.width, depth.height) == (640, 480)
    with Image.open(seven / "frame-000000.depth.png") as im:
        mm = np.asarray(im).astype(np.int64)
    mm[mm == 65535] = 0  # 7-Scenes' invalid marker; REP 118 says 0
    assert np.array_equal(ma.image_to_ndarray(depth), mm)
    assert {color.header.frame_id, depth.header.frame_id, first[CAMERA_INFO_TOPIC].header.frame_id} == {OPTICAL_FRAME}
    (static,) = first["/tf_static"].transforms
    assert (static.header.frame_id, static.child_frame_id) == (BASE_FRAME, OPTICAL_FRAME)
    assert np.allclose(ma.transform_to_matrix(static), T_BASE_OPTICAL)
    # The pose is only in the chain: world -> base_link (/tf) then base_link -> optical (/tf_static).
    pose0 = next(read_7scenes(seven, limit=1)).T_world_cam
    (t0,) = tf[0].transforms
    assert (t0.header.frame_id, t0.child_frame_id) == ("world", BASE_FRAME)
    assert np.allclose(ma.transform_to_matrix(t0) @ T_BASE_OPTICAL, pose0, atol=1e-9)
    assert len(tf) == FIRST // 2


def test_compressed_format_knows_jpeg_and_png_only():
    assert compressed_format(b"\xff\xd8\xff\xe0rest") == "rgb8; jpeg compressed bgr8"
    assert compressed_format(b"\x89PNG\r\n\x1a\nrest") == "rgb8; png compressed bgr8"
    with pytest.raises(DataError, match="not JPEG or PNG"):
        compressed_format(b"BM6\x00")


def _config_file(path: Path) -> Path:
    path.write_text(yaml.safe_dump({"gem_occ": {"ros__parameters": PARAMS}}))
    return path


def _api_map(frames: list[Observation]) -> Mapper:
    m = Mapper(MapperConfig.from_dict(PARAMS))
    for o in frames[0::2]:
        m.integrate(o)
    return m


def test_replayed_recording_agrees_with_held_out_depth_as_well_as_the_api_map(bag, frames, tmp_path, capsys):
    t0 = time.perf_counter()
    code = cli(
        [
            "replay",
            str(bag),
            "--out",
            str(tmp_path / "out"),
            "--config",
            str(_config_file(tmp_path / "params.yaml")),
            "--image-topic",
            COLOR_TOPIC,
            "--depth-topic",
            DEPTH_TOPIC,
            "--camera-info-topic",
            CAMERA_INFO_TOPIC,
            "--pose-source",
            "tf",
            "--map-frame",
            "world",
            "--no-progress",
        ]
    )
    replay_s = time.perf_counter() - t0
    assert code == 0, capsys.readouterr().err
    replayed = load_map(tmp_path / "out" / "map.gemocc")
    assert replayed.frames == FIRST // 2  # every frame of the bag integrated
    t0 = time.perf_counter()
    api = _api_map(frames)
    api_s = time.perf_counter() - t0

    held = _held_out(frames)
    r: DepthConsistency = depth_consistency(replayed, held, rays_per_frame=1000, seed=0)
    a: DepthConsistency = depth_consistency(api, held, rays_per_frame=1000, seed=0)
    report = f"replayed {r.to_dict()} ({replay_s:.1f} s), api {a.to_dict()} ({api_s:.1f} s)"
    assert r.rays == a.rays == 6000, report
    for m in (r, a):
        assert m.share_within >= MIN_SHARE_WITHIN, report
        assert m.median_error <= MAX_MEDIAN_ERROR, report
    assert r.share_within >= a.share_within - SHARE_TOLERANCE, report
    assert r.median_error <= a.median_error + 0.005, report
