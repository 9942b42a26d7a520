"""Tests of msg_adapters/pose.py."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from msg_adapters import (
    AdapterError,
    make_header,
    matrix_to_pose,
    matrix_to_pose_stamped,
    matrix_to_quaternion,
    matrix_to_transform,
    matrix_to_transform_stamped,
    odometry_to_matrix,
    pose_to_matrix,
    quaternion_to_matrix,
    stamp_to_ns,
    transform_to_matrix,
)


def random_T(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    T = np.eye(4)
    T[:3, :3] = quaternion_to_matrix(*q)
    T[:3, 3] = rng.normal(size=3) * 5
    return T


def test_pose_stamped_round_trip(flavour):
    rng = np.random.default_rng(1)
    for _ in range(20):
        T = random_T(rng)
        msg = matrix_to_pose_stamped(T, stamp=2.5, frame_id="map", msg_type=flavour.msg_type)
        assert type(msg) is flavour.cls("geometry_msgs/msg/PoseStamped")
        back = flavour.wire(msg)
        assert back.header.frame_id == "map" and stamp_to_ns(back.header.stamp) == 2_500_000_000
        np.testing.assert_allclose(pose_to_matrix(back), T, atol=1e-12)
        np.testing.assert_allclose(pose_to_matrix(back.pose), T, atol=1e-12)


def test_transform_stamped_round_trip(flavour):
    T = random_T(np.random.default_rng(2))
    msg = matrix_to_transform_stamped(
        T, stamp=1.0, frame_id="map", child_frame_id="cam_optical", msg_type=flavour.msg_type
    )
    assert type(msg) is flavour.cls("geometry_msgs/msg/TransformStamped")
    back = flavour.wire(msg)
    assert (back.header.frame_id, back.child_frame_id) == ("map", "cam_optical")
    np.testing.assert_allclose(transform_to_matrix(back), T, atol=1e-12)
    np.testing.assert_allclose(transform_to_matrix(back.transform), T, atol=1e-12)
    np.testing.assert_allclose(transform_to_matrix(matrix_to_transform(T, msg_type=flavour.msg_type)), T, atol=1e-12)
    np.testing.assert_allclose(pose_to_matrix(matrix_to_pose(T, msg_type=flavour.msg_type)), T, atol=1e-12)


def test_odometry(flavour):
    T = random_T(np.random.default_rng(3))
    cls = flavour.cls("nav_msgs/msg/Odometry")
    pose = matrix_to_pose(T, msg_type=flavour.msg_type)
    pwc = flavour.cls("geometry_msgs/msg/PoseWithCovariance")(pose=pose, covariance=np.zeros(36))
    twist_cls = flavour.cls("geometry_msgs/msg/TwistWithCovariance")
    vec = flavour.cls("geometry_msgs/msg/Vector3")
    twist = twist_cls(
        twist=flavour.cls("geometry_msgs/msg/Twist")(linear=vec(x=0.0, y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=0.0)),
        covariance=np.zeros(36),
    )
    odom = cls(header=make_header(1.0, "odom", msg_type=flavour.msg_type), child_frame_id="base", pose=pwc, twist=twist)
    back = flavour.wire(odom)
    np.testing.assert_allclose(odometry_to_matrix(back), T, atol=1e-12)
    np.testing.assert_allclose(pose_to_matrix(back), T, atol=1e-12)
    with pytest.raises(AdapterError, match=r"Odometry: .* is not a nav_msgs/Odometry"):
        odometry_to_matrix(pose)


def test_cross_implementation_wire(to_rosbags, to_rclpy, typestore):
    T = random_T(np.random.default_rng(4))
    rb = to_rosbags(matrix_to_pose_stamped(T, frame_id="map"), "geometry_msgs/msg/PoseStamped")
    np.testing.assert_allclose(pose_to_matrix(rb), T, atol=1e-12)
    rc = to_rclpy(matrix_to_transform_stamped(T, frame_id="map", child_frame_id="c", msg_type=typestore))
    np.testing.assert_allclose(transform_to_matrix(rc), T, atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-1, 1, allow_nan=False), min_size=4, max_size=4).filter(lambda q: sum(v * v for v in q) > 0.1)
)
def test_quaternion_round_trip(q):
    q = np.array(q) / np.linalg.norm(q)
    R = quaternion_to_matrix(*q)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    q2 = np.array(matrix_to_quaternion(R))
    assert q2[3] >= 0
    assert abs(abs(float(q2 @ q)) - 1.0) < 1e-9  # same rotation: q and -q are equal


def test_near_180_degree_rotations():
    for axis in np.eye(3):
        R = quaternion_to_matrix(*axis, 0.0)
        np.testing.assert_allclose(quaternion_to_matrix(*matrix_to_quaternion(R)), R, atol=1e-12)


def test_slightly_off_quaternion_is_normalized():
    R = quaternion_to_matrix(0.0, 0.0, 0.0, 1.0005)
    np.testing.assert_allclose(R, np.eye(3))


# --- bad input -----------------------------------------------------------------------------------------------


def _pose_stamped(flavour, q=(0.0, 0.0, 0.0, 1.0), p=(0.0, 0.0, 0.0)):
    msg = matrix_to_pose_stamped(np.eye(4), msg_type=flavour.msg_type)
    msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z, msg.pose.orientation.w = q
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = p
    return msg


def test_nan_in_pose(flavour):
    with pytest.raises(AdapterError, match=r"PoseStamped\.pose\.orientation: contains NaN") as e:
        pose_to_matrix(_pose_stamped(flavour, q=(0.0, math.nan, 0.0, 1.0)))
    assert e.value.field == "PoseStamped.pose.orientation"
    with pytest.raises(AdapterError, match=r"PoseStamped\.pose\.position: contains NaN or inf"):
        pose_to_matrix(_pose_stamped(flavour, p=(0.0, 0.0, math.inf)))


@pytest.mark.parametrize("q", [(0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.1), (1.0, 1.0, 0.0, 0.0)])
def test_non_unit_quaternion(flavour, q):
    with pytest.raises(AdapterError, match=r"PoseStamped\.pose\.orientation: quaternion norm .* is not 1"):
        pose_to_matrix(_pose_stamped(flavour, q=q))


def test_transform_nan(flavour):
    msg = matrix_to_transform_stamped(np.eye(4), msg_type=flavour.msg_type)
    msg.transform.rotation.w = math.nan
    with pytest.raises(AdapterError, match=r"TransformStamped\.transform\.rotation: contains NaN"):
        transform_to_matrix(msg)


@pytest.mark.parametrize(
    ("T", "match"),
    [
        (np.diag([1.0, 1.0, 1.1, 1.0]), r"T\.rotation: not orthonormal"),
        (np.diag([1.0, 1.0, -1.0, 1.0]), r"T\.rotation: is a reflection"),
        (np.full((4, 4), np.nan), "T: contains NaN or inf"),
        (np.eye(3), r"T: expected a 4x4 matrix, got shape \(3, 3\)"),
        (np.vstack([np.eye(4)[:3], [0, 0, 1, 1]]), r"T: last row must be \[0, 0, 0, 1\]"),
        ("eye", "T: not a numeric array"),
    ],
)
def test_bad_matrix(flavour, T, match):
    for build in (matrix_to_pose_stamped, matrix_to_transform_stamped, matrix_to_pose, matrix_to_transform):
        with pytest.raises(AdapterError, match=match):
            build(T, msg_type=flavour.msg_type)


def test_not_a_pose():
    with pytest.raises(AdapterError, match="is not a Pose, PoseStamped"):
        pose_to_matrix(object())
    with pytest.raises(AdapterError, match="msg_type: expected a geometry_msgs/msg/PoseStamped class"):
        matrix_to_pose_stamped(np.eye(4), msg_type=type(matrix_to_pose(np.eye(4))))


def test_bad_rotation_inputs():
    with pytest.raises(AdapterError, match="R: expected a finite 3x3 rotation"):
        matrix_to_quaternion(np.eye(4))
    with pytest.raises(AdapterError, match="orientation: not numbers"):
        quaternion_to_matrix("a", 0, 0, 1)
