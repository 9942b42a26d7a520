"""Tests of msg_adapters/camera_info.py."""

from __future__ import annotations

import numpy as np
import pytest

from msg_adapters import AdapterError, camera_info_to_intrinsics, camera_info_to_K, make_camera_info, stamp_to_ns

K = np.array([[525.0, 0.0, 319.5], [0.0, 520.0, 239.5], [0.0, 0.0, 1.0]])


def test_round_trip_through_wire(flavour):
    msg = make_camera_info(K, 640, 480, stamp=1.25, frame_id="cam_optical", msg_type=flavour.msg_type)
    assert type(msg) is flavour.cls("sensor_msgs/msg/CameraInfo")
    back = flavour.wire(msg)
    intr = camera_info_to_intrinsics(back)
    np.testing.assert_array_equal(intr.K, K)
    assert intr.size == (640, 480) and intr.distortion_model == "plumb_bob"
    assert intr.frame_id == "cam_optical" and not intr.is_distorted
    np.testing.assert_array_equal(intr.D, np.zeros(5))
    np.testing.assert_array_equal(np.asarray(back.p).reshape(3, 4)[:, :3], K)
    assert stamp_to_ns(back.header.stamp) == 1_250_000_000
    np.testing.assert_array_equal(camera_info_to_K(back), K)


def test_distortion_reported_and_optionally_rejected(flavour):
    D = [0.1, -0.2, 0.001, 0.002, 0.05]
    msg = flavour.wire(make_camera_info(K, 640, 480, D=D, msg_type=flavour.msg_type))
    intr = camera_info_to_intrinsics(msg)
    assert intr.is_distorted
    np.testing.assert_array_equal(intr.D, D)
    with pytest.raises(AdapterError, match=r"CameraInfo\.d: non-zero plumb_bob distortion"):
        camera_info_to_intrinsics(msg, require_pinhole=True)


def test_unknown_model_with_zero_coefficients_is_pinhole(flavour):
    msg = make_camera_info(K, 64, 48, D=[0.0] * 3, distortion_model="weird", msg_type=flavour.msg_type)
    assert camera_info_to_intrinsics(msg).distortion_model == "weird"
    empty = make_camera_info(K, 64, 48, D=[], distortion_model="", msg_type=flavour.msg_type)
    assert camera_info_to_intrinsics(flavour.wire(empty)).D.size == 0


def test_binning_and_roi(flavour):
    msg = make_camera_info(K, 640, 480, msg_type=flavour.msg_type)
    msg.binning_x = msg.binning_y = 2
    msg.roi.x_offset, msg.roi.y_offset, msg.roi.width, msg.roi.height = 100, 40, 400, 300
    intr = camera_info_to_intrinsics(flavour.wire(msg))
    assert intr.size == (200, 150)
    np.testing.assert_allclose(intr.K, [[262.5, 0, 109.75], [0, 260, 99.75], [0, 0, 1]])


# --- bad input -----------------------------------------------------------------------------------------------


def _msg(flavour, **changes):
    msg = make_camera_info(K, 640, 480, msg_type=flavour.msg_type)
    for key, value in changes.items():
        setattr(msg, key, np.asarray(value, np.float64) if key in ("k", "d") else value)
    return msg


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"k": np.zeros(9)}, r"CameraInfo\.k: focal length fx=0.0, fy=0.0 must be > 0"),
        ({"k": [525.0, 0, 319.5, 0, 0, 239.5, 0, 0, 1]}, r"CameraInfo\.k: focal length"),
        ({"k": [525.0, 0, 319.5, 0, 520, 239.5, 0, 0, 2]}, r"CameraInfo\.k: is not a pinhole matrix"),
        ({"k": [525.0, 0, 319.5, 0, np.nan, 239.5, 0, 0, 1]}, r"CameraInfo\.k: contains NaN"),
        ({"d": [0.1, 0.2, 0.0]}, r"CameraInfo\.d: plumb_bob expects \(5,\) coefficients, got 3"),
        (
            {"distortion_model": "kannala_brandt_9", "d": [0.1] * 9},
            r"CameraInfo\.distortion_model: unknown model 'kannala_brandt_9' with non-zero coefficients",
        ),
        ({"width": 0}, r"CameraInfo\.width/height: image size 0x480 must be positive"),
    ],
)
def test_rejects(flavour, changes, match):
    with pytest.raises(AdapterError, match=match):
        camera_info_to_intrinsics(_msg(flavour, **changes))


def test_rejects_wrong_k_length(typestore):
    # rclpy enforces 9 values on assignment; a rosbags message (or a corrupt bag) can carry any length.
    msg = make_camera_info(K, 640, 480, msg_type=typestore)
    msg.k = np.ones(6)
    with pytest.raises(AdapterError, match=r"CameraInfo\.k: has 6 values, expected 9") as e:
        camera_info_to_intrinsics(msg)
    assert e.value.field == "CameraInfo.k"


def test_make_rejects():
    with pytest.raises(AdapterError, match="K: focal length"):
        make_camera_info(np.diag([0.0, 1.0, 1.0]), 10, 10)
    with pytest.raises(AdapterError, match="K: has 4 values, expected 9"):
        make_camera_info(np.eye(2), 10, 10)
    with pytest.raises(AdapterError, match="width/height"):
        make_camera_info(K, 0, 10)


def test_not_a_camera_info():
    with pytest.raises(AdapterError, match="CameraInfo: cannot convert"):
        camera_info_to_intrinsics(object())
