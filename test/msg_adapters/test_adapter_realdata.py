"""The adapters on a real ROS 2 Humble MCAP (rosbag2 writer, rerun test asset), read with rosbags."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from msg_adapters import (
    camera_info_to_intrinsics,
    image_to_rgb,
    ndarray_to_image,
    pointcloud2_to_array,
    pointcloud2_to_xyz,
    stamp_to_ns,
)

BAG_DIR = Path("rerun_rosbag2_humble_mcap")  # under the realdata fixture's folder
TOPICS = ("/image", "/camera_info", "/point_cloud2")


@pytest.fixture(scope="module")
def messages(typestore, realdata):
    bag_dir = realdata / BAG_DIR
    files = sorted(bag_dir.rglob("*.mcap")) if bag_dir.is_dir() else []
    if not files:
        pytest.skip(f"real data incomplete: no .mcap under {bag_dir}")
    from rosbags.rosbag2 import Reader

    out: dict[str, list] = {t: [] for t in TOPICS}
    with Reader(files[0]) as reader:  # a bare .mcap (no metadata.yaml) is accepted
        conns = [c for c in reader.connections if c.topic in TOPICS]
        for conn, _, raw in reader.messages(connections=conns):
            out[conn.topic].append(typestore.deserialize_cdr(raw, conn.msgtype))
    return out


def test_image(messages, typestore):
    (msg,) = messages["/image"]
    assert (msg.encoding, msg.width, msg.height, msg.step) == ("rgb8", 640, 480, 1920)
    rgb = image_to_rgb(msg)
    assert rgb.shape == (480, 640, 3) and rgb.dtype == np.uint8
    np.testing.assert_array_equal(rgb.reshape(-1), msg.data)
    # Re-encode as the node would publish it and compare bytes on the wire.
    again = ndarray_to_image(rgb, "rgb8", stamp=msg.header.stamp, frame_id=msg.header.frame_id, msg_type=typestore)
    raw_in = typestore.serialize_cdr(msg, msg.__msgtype__)
    assert bytes(typestore.serialize_cdr(again, again.__msgtype__)) == bytes(raw_in)


def test_camera_info(messages):
    (msg,) = messages["/camera_info"]
    intr = camera_info_to_intrinsics(msg)
    np.testing.assert_array_equal(intr.K, [[500, 0, 320], [0, 500, 240], [0, 0, 1]])
    assert intr.size == (640, 480) and intr.distortion_model == "plumb_bob" and not intr.is_distorted
    assert intr.frame_id == "base_link"


def test_point_cloud2(messages):
    (msg,) = messages["/point_cloud2"]
    arr = pointcloud2_to_array(msg)
    assert arr.dtype.names == ("x", "y", "z", "intensity") and arr.shape == (msg.width * msg.height,)
    xyz = pointcloud2_to_xyz(msg)
    assert xyz.dtype == np.float32 and xyz.shape == (200, 3) and np.isfinite(xyz).all()
    raw = np.frombuffer(msg.data.tobytes(), "<f4").reshape(-1, 4)
    np.testing.assert_array_equal(xyz, raw[:, :3])
    assert stamp_to_ns(msg.header.stamp) > 0


def test_rclpy_reads_the_same(messages, to_rclpy):
    rc = to_rclpy(messages["/image"][0])
    np.testing.assert_array_equal(image_to_rgb(rc), image_to_rgb(messages["/image"][0]))
    np.testing.assert_array_equal(
        pointcloud2_to_xyz(to_rclpy(messages["/point_cloud2"][0])), pointcloud2_to_xyz(messages["/point_cloud2"][0])
    )
