"""gem-occ replay on bags laid out as real robots record them: topic types from the bag, literal topic flags,
a TF chain in a map frame not called map, clear errors when nothing matches, and outputs.mcap."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pytest
from bag_synth import make_frames
from blank_msgs import blank

import msg_adapters as ma
from gem_occ_ros.bag.frames import R_BASE_OPTICAL
from gem_occ_ros.bag.outputs import GRAPH_MARKERS_TOPIC, OCCUPANCY_GRID_TOPIC, OCCUPIED_VOXELS_TOPIC
from gem_occ_ros.bag.reader import BagReader
from gem_occ_ros.bag.writer import BagWriter
from gem_occ_ros.cli import main as cli
from gem_occ_ros.config import MapperConfig
from gem_occ_ros.mapper import load_map
from gem_occ_ros.types import Observation

# A RealSense-style layout (realsense2_camera names, colour through image_transport's compressed plugin).
COLOR = "/camera/color/image_raw/compressed"
INFO = "/camera/color/camera_info"
DEPTH = "/camera/aligned_depth_to_color/image_raw/compressedDepth"
ODOM = "/odom"
OPTICAL = "camera_color_optical_frame"
LITERAL_FLAGS = ["--image-topic", COLOR, "--camera-info-topic", INFO, "--depth-topic", DEPTH]


def _frames(n: int = 8) -> list[Observation]:
    return list(make_frames(n, h=48, w=64))


def _T_base_optical() -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R_BASE_OPTICAL
    T[:3, 3] = (0.1, 0.0, 0.3)  # the camera ahead of and above the robot's origin
    return T


def _write(path: Path, frames: Iterable[Observation], *, layout: str) -> Path:
    """A bag of ``frames``: ``raw`` (the node's default names, Image, PoseStamped), ``odom`` (CompressedImage PNG,
    compressedDepth, Odometry with the camera as child frame) or ``tf`` (the same images, poses only as
    /tf world -> base_link and /tf_static base_link -> camera_color_optical_frame)."""
    with BagWriter(path) as bag:
        ts = bag.typestore
        T_bo = _T_base_optical()
        for i, o in enumerate(frames):
            t = ma.sec_to_stamp(o.stamp, ts)
            t_ns = ma.stamp_to_ns(t)
            h, w = o.rgb.shape[:2]
            assert o.depth is not None
            if layout == "raw":
                frame = "camera_optical_frame"
                bag.write(
                    "/camera/camera_info", t_ns, ma.make_camera_info(o.K, w, h, stamp=t, frame_id=frame, msg_type=ts)
                )
                pose = ma.matrix_to_pose_stamped(o.T_world_cam, stamp=t, frame_id="map", msg_type=ts)
                bag.write("/camera/pose", t_ns, pose)
                depth = ma.depth_to_image(o.depth, encoding="16UC1", stamp=t, frame_id=frame, msg_type=ts)
                bag.write("/camera/depth", t_ns, depth)
                bag.write(
                    "/camera/image", t_ns, ma.ndarray_to_image(o.rgb, "rgb8", stamp=t, frame_id=frame, msg_type=ts)
                )
                continue
            if layout == "tf":
                if i == 0:
                    static = ma.matrix_to_transform_stamped(
                        T_bo, stamp=t, frame_id="base_link", child_frame_id=OPTICAL, msg_type=ts
                    )
                    bag.write("/tf_static", t_ns, ts.types["tf2_msgs/msg/TFMessage"](transforms=[static]))
                T_wb = np.asarray(o.T_world_cam) @ np.linalg.inv(T_bo)
                tf = ma.matrix_to_transform_stamped(
                    T_wb, stamp=t, frame_id="world", child_frame_id="base_link", msg_type=ts
                )
                bag.write("/tf", t_ns, ts.types["tf2_msgs/msg/TFMessage"](transforms=[tf]))
            bag.write(INFO, t_ns, ma.make_camera_info(o.K, w, h, stamp=t, frame_id=OPTICAL, msg_type=ts))
            if layout == "odom":
                odom = blank(
                    ts,
                    "nav_msgs/msg/Odometry",
                    header=ma.make_header(t, "map", msg_type=ts),
                    child_frame_id=OPTICAL,
                    pose=blank(
                        ts, "geometry_msgs/msg/PoseWithCovariance", pose=ma.matrix_to_pose(o.T_world_cam, msg_type=ts)
                    ),
                )
                bag.write(ODOM, t_ns, odom)
            bag.write(DEPTH, t_ns, ma.depth_to_compressed_depth(o.depth, stamp_ns=t_ns, frame_id=OPTICAL, msg_type=ts))
            image = ma.rgb_to_compressed_image(o.rgb, format="png", stamp_ns=t_ns, frame_id=OPTICAL, msg_type=ts)
            bag.write(COLOR, t_ns, image)
    return path


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def _answers(map_path: Path) -> dict[str, np.ndarray]:
    """Query answers over the box in front of the camera path, the wall (z = 2 m) included."""
    _shape, r = load_map(map_path).query_box(np.array([-0.5, -0.6, 0.2]), np.array([1.2, 0.6, 2.4]), 0.1)
    return {f: np.asarray(getattr(r, f)) for f in ("state", "label", "p_occ", "label_prob")}


def _same_map(a: Path, b: Path) -> bool:
    """The same answers (the files differ where the configuration they store differs, e.g. pose_source)."""
    x, y = _answers(a), _answers(b)
    return all(np.array_equal(x[f], y[f]) for f in x)


@pytest.fixture(scope="module")
def raw_map(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("raw")
    bag = _write(tmp / "bag", _frames(), layout="raw")
    assert cli(["replay", str(bag), "--out", str(tmp / "r"), "--no-progress", "--no-outputs"]) == 0
    return tmp / "r" / "map.gemocc"


def test_compressed_colour_and_odometry_on_literal_topics_give_the_raw_map(tmp_path, raw_map, capsys):
    bag = _write(tmp_path / "bag", _frames(), layout="odom")
    out = tmp_path / "r"
    assert cli(["replay", str(bag), "--out", str(out), "--no-progress", *LITERAL_FLAGS, "--pose-topic", ODOM]) == 0
    err = capsys.readouterr().err
    assert f"pose topic {ODOM} is nav_msgs/msg/Odometry: pose_source odom (the configuration says topic)" in err
    summary = _summary(out)
    assert summary["frames"] == 8 and summary["dropped"] == 0 and summary["gaussians"] > 0
    # PNG colour and millimetre depth are lossless for these frames: the same map as through raw Images.
    assert _same_map(out / "map.gemocc", raw_map)


def test_map_frame_world_with_a_tf_chain(tmp_path, raw_map, capsys):
    bag = _write(tmp_path / "bag", _frames(), layout="tf")
    out = tmp_path / "r"
    args = ["replay", str(bag), "--out", str(out), "--no-progress", *LITERAL_FLAGS, "--pose-source", "tf"]
    assert cli([*args, "--map-frame", "world"]) == 0
    summary = _summary(out)
    assert summary["frames"] == 8 and summary["dropped"] == 0
    # T_world_cam = T_world_base @ T_base_optical: the map of the poses themselves, up to rounding.
    states, ref = _answers(out / "map.gemocc")["state"], _answers(raw_map)["state"]
    assert (states == ref).mean() > 0.99 and (ref == 2).any()
    # In the default map frame "map" no transform exists: nothing integrates, and the command says so.
    assert cli([*args, "--no-outputs"]) == 2
    err = capsys.readouterr().err
    assert "frame 'map' is unknown (known frames: base_link, camera_color_optical_frame, world)" in err
    assert "check --map-frame" in err


def test_tf_topic_flags_route_renamed_tf_topics(tmp_path):
    bag = _write(tmp_path / "bag", _frames(4), layout="tf")
    renamed = tmp_path / "renamed"
    with BagReader(bag) as src, BagWriter(renamed) as dst:
        for raw, _msg in src.messages():
            name = {"/tf": "/robot/tf", "/tf_static": "/robot/tf_static"}.get(raw.topic, raw.topic)
            dst.add_topic(name, raw.msgtype)
            dst.write_raw(name, raw.timestamp, raw.data)
    base = ["replay", str(renamed), "--no-progress", "--no-outputs", *LITERAL_FLAGS, "--pose-source", "tf"]
    base += ["--map-frame", "world"]
    assert cli([*base, "--out", str(tmp_path / "a")]) == 2  # /tf and /tf_static are not in this bag
    assert (
        cli([*base, "--out", str(tmp_path / "b"), "--tf-topic", "/robot/tf", "--tf-static-topic", "/robot/tf_static"])
        == 0
    )
    assert _summary(tmp_path / "b")["frames"] == 4


def test_literal_image_topic_on_the_default_layout(tmp_path, raw_map):
    bag = _write(tmp_path / "bag", _frames(), layout="raw")
    out = tmp_path / "r"
    assert cli(["replay", str(bag), "--out", str(out), "--no-progress", "--image-topic", "/camera/image"]) == 0
    assert _digest(out / "map.gemocc") == _digest(raw_map)


def test_literal_topic_with_several_cameras_is_an_error_naming_the_flag(tmp_path, capsys):
    bag = _write(tmp_path / "bag", _frames(2), layout="raw")
    args = ["replay", str(bag), "--out", str(tmp_path / "r"), "--camera", "a", "--camera", "b"]
    assert cli([*args, "--image-topic", "/camera/image"]) == 2
    err = capsys.readouterr().err
    assert "--image-topic /camera/image" in err and "['a', 'b']" in err and "Traceback" not in err


def test_nothing_matches_lists_the_bag_topics(tmp_path, capsys):
    bag = _write(tmp_path / "bag", _frames(2), layout="odom")
    assert cli(["replay", str(bag), "--out", str(tmp_path / "r"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "--image-topic expected /camera/image" in err
    assert f"its image topics: {COLOR} (sensor_msgs/msg/CompressedImage)" in err
    assert f"{ODOM} (nav_msgs/msg/Odometry)" in err and f"{INFO} (sensor_msgs/msg/CameraInfo)" in err
    assert not (tmp_path / "r").exists()


def test_a_topic_of_an_unusable_type_is_refused(tmp_path, capsys):
    bag = _write(tmp_path / "bag", _frames(2), layout="odom")
    args = ["replay", str(bag), "--out", str(tmp_path / "r"), *LITERAL_FLAGS[:4], "--pose-topic", INFO]
    assert cli(args) == 2
    err = capsys.readouterr().err
    assert f"--pose-topic {INFO} is sensor_msgs/msg/CameraInfo; accepted: geometry_msgs/msg/PoseStamped or " in err
    assert "Traceback" not in err
    assert cli(["replay", str(bag), "--out", str(tmp_path / "r"), "--image-topic", INFO]) == 2
    assert f"--image-topic {INFO} is sensor_msgs/msg/CameraInfo" in capsys.readouterr().err


def test_missing_pose_topic_with_tf_in_the_bag_hints_at_pose_source_tf(tmp_path, capsys):
    bag = _write(tmp_path / "bag", _frames(2), layout="tf")
    assert cli(["replay", str(bag), "--out", str(tmp_path / "r"), *LITERAL_FLAGS]) == 2
    err = capsys.readouterr().err
    assert "--pose-topic expected /camera/pose" in err and "--pose-source tf --map-frame FRAME" in err


def test_nav2_turtlebot_recording_has_no_image_topic(realdata, tmp_path, capsys):
    bag = realdata / "evo_testdata/test/data/nav2_turtlebot.mcap"
    if not bag.is_file():
        pytest.skip(f"evo's Nav2 TurtleBot recording {bag} is absent")
    assert cli(["replay", str(bag), "--out", str(tmp_path / "r"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "the bag has no image topic" in err and "Traceback" not in err and err.count("\n") == 1
    for topic, msgtype in (("/odom", "nav_msgs/msg/Odometry"), ("/tf", "tf2_msgs/msg/TFMessage")):
        assert f"{topic} ({msgtype})" in err


def test_outputs_mcap_holds_the_map_over_message_time(tmp_path, raw_map):
    cfg = tmp_path / "gem_occ.yaml"
    config = MapperConfig(publish_rate=5.0)
    # A band around the wall (z = 2 m in the map frame of these frames): its cells are obstacles in the grid.
    config.node.grid_min_z, config.node.grid_max_z = 1.5, 2.5
    config.to_yaml(cfg)
    bag = _write(tmp_path / "bag", _frames(), layout="raw")
    out = tmp_path / "r"
    assert cli(["replay", str(bag), "--out", str(out), "--no-progress", "--config", str(cfg)]) == 0
    # Writing the outputs (integrating queued frames early, before each publish) leaves the map as it is.
    assert _same_map(out / "map.gemocc", raw_map)
    args = ["replay", str(bag), "--out", str(tmp_path / "quiet"), "--no-progress", "--config", str(cfg)]
    assert cli([*args, "--no-outputs"]) == 0
    assert _digest(tmp_path / "quiet" / "map.gemocc") == _digest(out / "map.gemocc")
    assert not (tmp_path / "quiet" / "outputs.mcap").exists()
    assert _summary(out)["outputs"] == str(out / "outputs.mcap")
    assert (out / "outputs.mcap").is_file() and not (out / "outputs.mcap.partial").exists()
    with BagReader(out / "outputs.mcap") as outputs:
        assert set(outputs.topics) == {OCCUPIED_VOXELS_TOPIC, GRAPH_MARKERS_TOPIC, OCCUPANCY_GRID_TOPIC}
        by_topic: dict[str, list] = {t: [] for t in outputs.topics}
        for raw, msg in outputs.messages():
            by_topic[raw.topic].append((raw.timestamp, msg))
    clouds = by_topic[OCCUPIED_VOXELS_TOPIC]
    # 8 frames over 0.7 s at 5 Hz: publishes at 0.2, 0.4, 0.6 s and the final map at the end.
    assert len(clouds) >= 3 and all(len(v) == len(clouds) for v in by_topic.values())
    stamps = [t for t, _ in clouds]
    assert stamps == sorted(stamps) and stamps[-1] == ma.stamp_to_ns(ma.sec_to_stamp(100.7))
    sizes = [len(ma.pointcloud2_to_voxels(m)[0]) for _, m in clouds]
    assert sizes[-1] > sizes[0]  # the map grows
    last = clouds[-1][1]
    assert last.header.frame_id == "map"
    markers = by_topic[GRAPH_MARKERS_TOPIC][-1][1].markers
    assert markers[0].action == 3 and any(m.type == 1 for m in markers)  # DELETEALL, then a submap box
    grid = ma.occupancy_grid_to_array(by_topic[OCCUPANCY_GRID_TOPIC][-1][1])
    assert (grid.data == 100).sum() > 100  # the wall
    # Run again into the same folder without outputs: the old outputs.mcap stays; with outputs it is replaced.
    assert cli(["replay", str(bag), "--out", str(out), "--no-progress", "--no-outputs"]) == 0
    assert _summary(out)["outputs"] is None
    assert cli(["replay", str(bag), "--out", str(out), "--no-progress"]) == 0
    with BagReader(out / "outputs.mcap") as again:
        assert again.topics[OCCUPIED_VOXELS_TOPIC].count == 1  # publish_rate 1 Hz: only the final map
