"""Recordings made by others: a ROS 2 Humble MCAP (rerun's test asset) and evo's Nav2 TurtleBot 4 MCAP.

The Humble bag has CompressedImage, Image and CameraInfo topics but no pose, no TF and no depth: replaying it
through its CompressedImage topic must say which pose input is missing and what the bag has, not crash or
write an empty map. The Nav2 bag has /odom and /tf from one robot: each Odometry must be the /tf transform
odom -> base_link at its stamp, and an Odometry pose composed with the robot's static TF to the camera (what
``pose_source: odom`` does) must equal the TF chain odom -> camera optical frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import msg_adapters as ma
from gem_occ_ros.bag.reader import BagReader
from gem_occ_ros.cli import main as cli
from gem_occ_ros.tf_buffer import TransformBuffer

HUMBLE = "rerun_rosbag2_humble_mcap/crates/store/re_data_loader/tests/assets/rosbag2_2025_09_10-13_03_56_0.mcap"
NAV2 = "evo_testdata/test/data/nav2_turtlebot.mcap"
NAV2_CAMERA = "oakd_rgb_camera_optical_frame"


def _bag(realdata: Path, rel: str) -> Path:
    path = realdata / rel
    if not path.is_file():
        pytest.skip(f"{path} is absent")
    return path


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        ([], ["--pose-topic", "/camera/pose", "not in the bag"]),
        (["--pose-source", "odom", "--pose-topic", "/odom"], ["--pose-topic", "/odom", "not in the bag"]),
        (["--pose-source", "tf"], ["--pose-source tf", "neither /tf nor /tf_static is in the bag"]),
    ],
)
def test_humble_compressed_image_without_a_pose_says_what_is_missing(realdata, tmp_path, capsys, extra, words):
    bag = _bag(realdata, HUMBLE)
    args = ["replay", str(bag), "--out", str(tmp_path / "out"), "--no-progress"]
    args += ["--image-topic", "/compressed_image", "--camera-info-topic", "/camera_info", *extra]
    assert cli(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("gem-occ replay: error:") and err.count("\n") == 1, err  # one line, no traceback
    for w in words:
        assert w in err, err
    assert "/compressed_image (sensor_msgs/msg/CompressedImage)" in err, err  # what the bag does have
    assert not (tmp_path / "out" / "map.gemocc").exists()


@pytest.fixture(scope="module")
def nav2(realdata: Path) -> tuple[list[object], TransformBuffer]:
    """The bag's Odometry messages and a TF buffer holding all of its /tf and /tf_static."""
    odom: list[object] = []
    tf = TransformBuffer(cache_time=1e6)  # the whole recording
    with BagReader(_bag(realdata, NAV2)) as bag:
        for rec, msg in bag.messages(topics={"/odom", "/tf", "/tf_static"}):
            if rec.topic == "/odom":
                odom.append(msg)
                continue
            for tr in msg.transforms:
                t, q = tr.transform.translation, tr.transform.rotation
                tf.set_transform(
                    tr.header.frame_id,
                    tr.child_frame_id,
                    ma.stamp_to_ns(tr.header.stamp),
                    np.array((t.x, t.y, t.z)),
                    np.array((q.x, q.y, q.z, q.w)),
                    static=rec.topic == "/tf_static",
                )
    return odom, tf


def test_nav2_odometry_is_the_tf_odom_to_base_transform_at_its_stamp(nav2):
    odom, tf = nav2
    assert len(odom) == 2639
    assert {(o.header.frame_id, o.child_frame_id) for o in odom} == {("odom", "base_link")}
    for o in odom:
        stamp = ma.stamp_to_ns(o.header.stamp)
        assert np.allclose(ma.odometry_to_matrix(o), tf.lookup("odom", "base_link", stamp), atol=1e-9)


def test_nav2_odometry_through_the_static_tf_reaches_the_camera_as_the_tf_chain_does(nav2):
    odom, tf = nav2
    T_base_cam = tf.lookup("base_link", NAV2_CAMERA)  # static: shell_link -> oakd bracket -> oakd_link -> optical
    assert not np.allclose(T_base_cam, np.eye(4))
    for o in odom[:: max(1, len(odom) // 50)]:
        stamp = ma.stamp_to_ns(o.header.stamp)
        via_odom = ma.odometry_to_matrix(o) @ T_base_cam
        assert np.allclose(via_odom, tf.lookup("odom", NAV2_CAMERA, stamp), atol=1e-9)
