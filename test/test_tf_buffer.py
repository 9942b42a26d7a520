"""TransformBuffer: chains, interpolation (slerp), static vs dynamic, clear errors when missing or too old."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gem_occ_ros.tf_buffer import (
    ConnectivityError,
    ExtrapolationError,
    TransformBuffer,
    matrix_from_tq,
    quat_slerp,
)

S = 1_000_000_000


def qz(angle: float) -> np.ndarray:
    """Quaternion (x, y, z, w) of a rotation about z."""
    return np.array([0.0, 0.0, math.sin(angle / 2), math.cos(angle / 2)])


def rz(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def test_matrix_from_tq_matches_rotation():
    T = matrix_from_tq(np.array([1.0, 2.0, 3.0]), qz(0.7))
    np.testing.assert_allclose(T[:3, :3], rz(0.7), atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], [1, 2, 3])


def test_slerp_midpoint_and_short_arc():
    np.testing.assert_allclose(quat_slerp(qz(0.0), qz(1.0), 0.5), qz(0.5), atol=1e-12)
    # -q is the same rotation: interpolation takes the short way round.
    q = quat_slerp(qz(0.2), -qz(0.4), 0.5)
    np.testing.assert_allclose(matrix_from_tq(np.zeros(3), q)[:3, :3], rz(0.3), atol=1e-12)


def test_interpolation_between_stamps():
    buf = TransformBuffer()
    buf.set_transform("map", "cam", 1 * S, [0, 0, 0], qz(0.0))
    buf.set_transform("map", "cam", 2 * S, [2, 0, 0], qz(1.0))
    T = buf.lookup("map", "cam", int(1.25 * S))
    np.testing.assert_allclose(T[:3, 3], [0.5, 0, 0], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3], rz(0.25), atol=1e-12)
    np.testing.assert_allclose(buf.lookup("map", "cam", 2 * S)[:3, 3], [2, 0, 0])  # exact stamp
    np.testing.assert_allclose(buf.lookup("map", "cam")[:3, 3], [2, 0, 0])  # None = latest


def test_out_of_order_samples_are_sorted():
    buf = TransformBuffer()
    buf.set_transform("map", "cam", 3 * S, [3, 0, 0], qz(0))
    buf.set_transform("map", "cam", 1 * S, [1, 0, 0], qz(0))
    np.testing.assert_allclose(buf.lookup("map", "cam", 2 * S)[:3, 3], [2, 0, 0])


def test_chain_and_inverse_direction():
    buf = TransformBuffer()
    buf.set_transform("map", "odom", 0, [1, 0, 0], qz(math.pi / 2), static=True)
    buf.set_transform("odom", "base", 1 * S, [0, 1, 0], qz(0))
    buf.set_transform("odom", "base", 3 * S, [0, 3, 0], qz(0))
    buf.set_transform("base", "cam", 0, [0, 0, 1], qz(0), static=True)
    T = buf.lookup("map", "cam", 2 * S)
    # map <- odom rotates by 90 deg about z: odom (0, 2, 1) maps to (-2, 0, 1) + (1, 0, 0).
    np.testing.assert_allclose(T[:3, 3], [-1, 0, 1], atol=1e-12)
    T_inv = buf.lookup("cam", "map", 2 * S)
    np.testing.assert_allclose(T_inv @ T, np.eye(4), atol=1e-12)
    # Two leaves under a common ancestor: base -> cam and base -> lidar.
    buf.set_transform("base", "lidar", 0, [0, 0, 2], qz(0), static=True)
    np.testing.assert_allclose(buf.lookup("lidar", "cam", 2 * S)[:3, 3], [0, 0, -1], atol=1e-12)
    assert buf.lookup("cam", "cam").tolist() == np.eye(4).tolist()


def test_static_never_expires_dynamic_does():
    buf = TransformBuffer(cache_time=1.0)
    buf.set_transform("map", "fixed", 0, [5, 0, 0], qz(0), static=True)
    for t in range(10):
        buf.set_transform("map", "cam", t * S, [t, 0, 0], qz(0))
    # Static holds at any time, long after its stamp.
    np.testing.assert_allclose(buf.lookup("map", "fixed", 1000 * S)[:3, 3], [5, 0, 0])
    # Dynamic history keeps 1 s behind the newest sample.
    with pytest.raises(ExtrapolationError, match="too old") as exc:
        buf.lookup("map", "cam", 5 * S)
    assert exc.value.future is False
    assert "oldest kept is 8.000 s" in str(exc.value)
    np.testing.assert_allclose(buf.lookup("map", "cam", int(8.5 * S))[:3, 3], [8.5, 0, 0])


def test_future_stamp_is_not_yet_available():
    buf = TransformBuffer()
    buf.set_transform("map", "cam", 1 * S, [0, 0, 0], qz(0))
    with pytest.raises(ExtrapolationError, match="not yet available") as exc:
        buf.lookup("map", "cam", int(1.5 * S))
    assert exc.value.future is True
    assert "0.500 s behind" in str(exc.value)


def test_tolerance_uses_nearest_sample():
    buf = TransformBuffer(tolerance=0.1)
    buf.set_transform("map", "cam", 1 * S, [1, 0, 0], qz(0))
    np.testing.assert_allclose(buf.lookup("map", "cam", int(1.05 * S))[:3, 3], [1, 0, 0])
    with pytest.raises(ExtrapolationError):
        buf.lookup("map", "cam", int(1.2 * S))


def test_unknown_and_unconnected_frames():
    buf = TransformBuffer()
    buf.set_transform("map", "cam", 0, [0, 0, 0], qz(0), static=True)
    buf.set_transform("world", "robot", 0, [0, 0, 0], qz(0), static=True)
    with pytest.raises(ConnectivityError, match=r"'ghost' is unknown.*known frames: cam, map, robot, world"):
        buf.lookup("map", "ghost")
    with pytest.raises(ConnectivityError, match="not connected"):
        buf.lookup("map", "robot")
    assert not buf.can_transform("map", "robot")
    assert buf.can_transform("map", "cam")


def test_bad_transforms_are_refused():
    buf = TransformBuffer()
    with pytest.raises(Exception, match="own parent"):
        buf.set_transform("a", "a", 0, [0, 0, 0], qz(0))
    with pytest.raises(Exception, match="non-finite"):
        buf.set_transform("a", "b", 0, [np.nan, 0, 0], qz(0))
    with pytest.raises(Exception, match="zero quaternion"):
        buf.set_transform("a", "b", 0, [0, 0, 0], [0, 0, 0, 0])


def test_reparenting_replaces_the_edge_and_leading_slash_is_ignored():
    buf = TransformBuffer()
    buf.set_transform("/odom", "cam", 0, [1, 0, 0], qz(0), static=True)
    buf.set_transform("map", "cam", 0, [2, 0, 0], qz(0), static=True)
    np.testing.assert_allclose(buf.lookup("/map", "cam")[:3, 3], [2, 0, 0])
    assert buf.latest_stamp() is None


def test_clear_dynamic_keeps_static_transforms():
    buf = TransformBuffer()
    q = np.array([0.0, 0.0, 0.0, 1.0])
    buf.set_transform("base", "camera", 0, np.array([0.1, 0.0, 0.0]), q, static=True)
    buf.set_transform("odom", "base", 5, np.array([1.0, 0.0, 0.0]), q)
    buf.clear_dynamic()
    assert buf.frames == ["base", "camera"]
    assert buf.lookup("base", "camera")[0, 3] == pytest.approx(0.1)
    assert not buf.can_transform("odom", "camera")
