"""Pose / Transform / Odometry messages <-> 4x4 rigid transforms."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from msg_adapters._msg import guard, related, resolve
from msg_adapters.errors import AdapterError
from msg_adapters.time import StampLike, header_for

__all__ = [
    "matrix_to_pose",
    "matrix_to_pose_stamped",
    "matrix_to_quaternion",
    "matrix_to_transform",
    "matrix_to_transform_stamped",
    "odometry_to_matrix",
    "pose_to_matrix",
    "quaternion_to_matrix",
    "transform_to_matrix",
]

QUAT_TOL = 1e-3
"""Default tolerance on | |q| - 1 | (float32 sources are off by ~1e-7; anything beyond 1e-3 is a bug upstream)."""
ROT_TOL = 1e-5
"""Default tolerance on max |R^T R - I| and on the last row of a 4x4."""


def _finite(values: tuple[float, ...], field: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in values)
    except (TypeError, ValueError) as e:
        raise AdapterError(field, f"not numbers ({e})") from e
    if not all(math.isfinite(v) for v in vals):
        raise AdapterError(field, f"contains NaN or inf: {vals}")
    return vals


@guard("orientation")
def quaternion_to_matrix(x: float, y: float, z: float, w: float, *, tol: float = QUAT_TOL) -> np.ndarray:
    """Return the (3, 3) rotation of quaternion (x, y, z, w), normalized; raise if NaN or |q| is off by > tol."""
    return _quat_to_R((x, y, z, w), "orientation", tol)


def _quat_to_R(q: tuple[float, ...], field: str, tol: float) -> np.ndarray:
    x, y, z, w = _finite(q, field)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not abs(n - 1.0) <= tol:
        raise AdapterError(field, f"quaternion norm {n:.6g} is not 1 (tolerance {tol})")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _unwrap(msg: Any) -> tuple[Any, str]:
    """Find the innermost Pose or Transform of a message, and the field path for error messages."""
    path = type(msg).__name__.split("__")[-1]
    for _ in range(3):  # Odometry -> PoseWithCovariance -> Pose is the deepest nesting
        if hasattr(msg, "orientation") and hasattr(msg, "position"):
            return msg, path
        if hasattr(msg, "rotation") and hasattr(msg, "translation"):
            return msg, path
        if hasattr(msg, "pose"):
            msg, path = msg.pose, f"{path}.pose"
        elif hasattr(msg, "transform"):
            msg, path = msg.transform, f"{path}.transform"
        else:
            break
    raise AdapterError(path, "is not a Pose, PoseStamped, PoseWithCovariance(Stamped), Odometry or Transform(Stamped)")


def _to_matrix(msg: Any, tol: float) -> np.ndarray:
    inner, path = _unwrap(msg)
    if hasattr(inner, "orientation"):
        q, t, qname, tname = inner.orientation, inner.position, "orientation", "position"
    else:
        q, t, qname, tname = inner.rotation, inner.translation, "rotation", "translation"
    T = np.eye(4)
    T[:3, :3] = _quat_to_R((q.x, q.y, q.z, q.w), f"{path}.{qname}", tol)
    T[:3, 3] = _finite((t.x, t.y, t.z), f"{path}.{tname}")
    return T


@guard("pose")
def pose_to_matrix(msg: Any, *, tol: float = QUAT_TOL) -> np.ndarray:
    """Return the (4, 4) float64 transform of a Pose, PoseStamped, PoseWithCovariance(Stamped) or Odometry.

    Transform and TransformStamped are accepted too. The quaternion is normalized; NaN or a norm off by more
    than ``tol`` raises AdapterError naming the field. For a PoseStamped the result is T_frame_id_pose.
    """
    return _to_matrix(msg, tol)


@guard("transform")
def transform_to_matrix(msg: Any, *, tol: float = QUAT_TOL) -> np.ndarray:
    """Return T_parent_child (4, 4) of a TransformStamped (parent = header.frame_id) or Transform."""
    return _to_matrix(msg, tol)


@guard("odometry")
def odometry_to_matrix(msg: Any, *, tol: float = QUAT_TOL) -> np.ndarray:
    """Return T_frame_id_child_frame_id (4, 4) of a nav_msgs/Odometry (its pose; covariance ignored)."""
    if not hasattr(msg, "child_frame_id"):
        raise AdapterError("Odometry", f"{type(msg).__name__} is not a nav_msgs/Odometry")
    return _to_matrix(msg, tol)


def _check_matrix(T: Any, tol: float) -> np.ndarray:
    try:
        T = np.asarray(T, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise AdapterError("T", f"not a numeric array ({e})") from e
    if T.shape != (4, 4):
        raise AdapterError("T", f"expected a 4x4 matrix, got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise AdapterError("T", "contains NaN or inf")
    if np.abs(T[3] - (0.0, 0.0, 0.0, 1.0)).max() > tol:
        raise AdapterError("T", f"last row must be [0, 0, 0, 1], got {T[3].tolist()}")
    R = T[:3, :3]
    err = np.abs(R.T @ R - np.eye(3)).max()
    if err > tol:
        raise AdapterError("T.rotation", f"not orthonormal (max |R^T R - I| = {err:.3g} > {tol})")
    if np.linalg.det(R) < 0:
        raise AdapterError("T.rotation", "is a reflection (det < 0)")
    return T


@guard("R")
def matrix_to_quaternion(R: np.ndarray) -> tuple[float, float, float, float]:
    """Return the unit quaternion (x, y, z, w), w >= 0, of a (3, 3) rotation (Shepperd's method, stable)."""
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise AdapterError("R", f"expected a finite 3x3 rotation, got shape {R.shape}")
    m00, m11, m22 = R[0, 0], R[1, 1], R[2, 2]
    tr = m00 + m11 + m22
    # Pick the largest of 4w^2, 4x^2, 4y^2, 4z^2 to divide by, avoiding cancellation near 180 degrees.
    if tr >= max(m00, m11, m22):
        s = math.sqrt(max(tr + 1.0, 0.0)) * 2
        q = ((R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s)
    elif m00 >= m11 and m00 >= m22:
        s = math.sqrt(max(1.0 + m00 - m11 - m22, 0.0)) * 2
        q = (0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s)
    elif m11 >= m22:
        s = math.sqrt(max(1.0 + m11 - m00 - m22, 0.0)) * 2
        q = ((R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s)
    else:
        s = math.sqrt(max(1.0 + m22 - m00 - m11, 0.0)) * 2
        q = ((R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s)
    n = math.sqrt(sum(v * v for v in q))
    sign = -1.0 if q[3] < 0 else 1.0
    x, y, z, w = (float(sign * v / n) for v in q)
    return x, y, z, w


def _build_pose(cls: type, T: np.ndarray) -> Any:
    x, y, z, w = matrix_to_quaternion(T[:3, :3])
    point = related(cls, "geometry_msgs/msg/Point")
    quat = related(cls, "geometry_msgs/msg/Quaternion")
    tx, ty, tz = (float(v) for v in T[:3, 3])
    return cls(position=point(x=tx, y=ty, z=tz), orientation=quat(x=x, y=y, z=z, w=w))


def _build_transform(cls: type, T: np.ndarray) -> Any:
    x, y, z, w = matrix_to_quaternion(T[:3, :3])
    vec = related(cls, "geometry_msgs/msg/Vector3")
    quat = related(cls, "geometry_msgs/msg/Quaternion")
    tx, ty, tz = (float(v) for v in T[:3, 3])
    return cls(translation=vec(x=tx, y=ty, z=tz), rotation=quat(x=x, y=y, z=z, w=w))


@guard("T")
def matrix_to_pose(T: np.ndarray, *, tol: float = ROT_TOL, msg_type: Any = None) -> Any:
    """Build a geometry_msgs/Pose from a 4x4 rigid transform (rejects NaN, non-orthonormal R, reflections)."""
    T = _check_matrix(T, tol)
    return _build_pose(resolve(msg_type, "geometry_msgs/msg/Pose"), T)


@guard("T")
def matrix_to_pose_stamped(
    T: np.ndarray, *, stamp: StampLike = None, frame_id: str = "", tol: float = ROT_TOL, msg_type: Any = None
) -> Any:
    """Build a geometry_msgs/PoseStamped (pose of the body in ``frame_id``) from a 4x4 rigid transform.

    Args:
        T: (4, 4) T_frame_body.
        stamp: None, seconds, or a Time message.
        frame_id: Parent frame (e.g. ``map``).
        tol: Orthonormality tolerance.
        msg_type: None (rclpy), a PoseStamped class, or a rosbags typestore.
    """
    T = _check_matrix(T, tol)
    cls = resolve(msg_type, "geometry_msgs/msg/PoseStamped")
    pose = _build_pose(related(cls, "geometry_msgs/msg/Pose"), T)
    return cls(header=header_for(cls, stamp, frame_id), pose=pose)


@guard("T")
def matrix_to_transform(T: np.ndarray, *, tol: float = ROT_TOL, msg_type: Any = None) -> Any:
    """Build a geometry_msgs/Transform from a 4x4 rigid transform."""
    T = _check_matrix(T, tol)
    return _build_transform(resolve(msg_type, "geometry_msgs/msg/Transform"), T)


@guard("T")
def matrix_to_transform_stamped(
    T: np.ndarray,
    *,
    stamp: StampLike = None,
    frame_id: str = "",
    child_frame_id: str = "",
    tol: float = ROT_TOL,
    msg_type: Any = None,
) -> Any:
    """Build a geometry_msgs/TransformStamped T_frame_id_child_frame_id from a 4x4 rigid transform.

    Args:
        T: (4, 4) transform mapping child coordinates into ``frame_id``.
        stamp: None, seconds, or a Time message.
        frame_id: Parent frame.
        child_frame_id: Child frame.
        tol: Orthonormality tolerance.
        msg_type: None (rclpy), a TransformStamped class, or a rosbags typestore.
    """
    T = _check_matrix(T, tol)
    if not isinstance(child_frame_id, str):
        raise AdapterError("child_frame_id", f"expected str, got {type(child_frame_id).__name__}")
    cls = resolve(msg_type, "geometry_msgs/msg/TransformStamped")
    tf = _build_transform(related(cls, "geometry_msgs/msg/Transform"), T)
    return cls(header=header_for(cls, stamp, frame_id), child_frame_id=child_frame_id, transform=tf)
