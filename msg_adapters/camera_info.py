"""sensor_msgs/CameraInfo -> pinhole intrinsics, and back."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from msg_adapters._msg import guard, related, resolve
from msg_adapters.errors import AdapterError
from msg_adapters.time import StampLike, header_for

__all__ = [
    "DISTORTION_MODELS",
    "CameraIntrinsics",
    "camera_info_to_K",
    "camera_info_to_intrinsics",
    "make_camera_info",
]

DISTORTION_MODELS: dict[str, tuple[int, ...]] = {
    "plumb_bob": (5,),
    "rational_polynomial": (8, 12, 14),
    "equidistant": (4,),
}
"""Known distortion models and the accepted coefficient counts (an empty D is always accepted)."""


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of the image as published (binning and ROI already applied).

    Attributes:
        K: (3, 3) float64 intrinsics.
        width: Image width in pixels.
        height: Image height in pixels.
        distortion_model: ``CameraInfo.distortion_model`` as given.
        D: (n,) float64 distortion coefficients.
        frame_id: ``header.frame_id`` (the optical frame).
    """

    K: np.ndarray
    width: int
    height: int
    distortion_model: str
    D: np.ndarray
    frame_id: str = ""

    @property
    def size(self) -> tuple[int, int]:
        """(width, height)."""
        return self.width, self.height

    @property
    def is_distorted(self) -> bool:
        """True when any distortion coefficient is non-zero (the image is not a rectified pinhole image)."""
        return bool(np.any(self.D != 0))


def _floats(value: Any, field: str, n: int | None = None) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as e:
        raise AdapterError(field, f"not a list of numbers ({e})") from e
    if n is not None and arr.size != n:
        raise AdapterError(field, f"has {arr.size} values, expected {n}")
    if not np.all(np.isfinite(arr)):
        raise AdapterError(field, "contains NaN or inf")
    return arr


def _check_K(K: np.ndarray, field: str) -> None:
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise AdapterError(field, f"focal length fx={K[0, 0]}, fy={K[1, 1]} must be > 0 (camera not calibrated?)")
    if abs(K[1, 0]) > 1e-9 or abs(K[2, 0]) > 1e-9 or abs(K[2, 1]) > 1e-9 or abs(K[2, 2] - 1.0) > 1e-9:
        raise AdapterError(field, f"is not a pinhole matrix (expected [.., .., ..; 0, .., ..; 0, 0, 1]), got {K}")


@guard("CameraInfo")
def camera_info_to_intrinsics(msg: Any, *, require_pinhole: bool = False) -> CameraIntrinsics:
    """Read K, image size and distortion from a CameraInfo (rclpy or rosbags).

    Binning and a non-empty ROI are applied as ``image_geometry`` does, so K and the size describe the image
    actually published.

    Args:
        msg: sensor_msgs/CameraInfo.
        require_pinhole: Also reject non-zero distortion (for consumers that cannot undistort).

    Raises:
        AdapterError: wrong K length, zero or negative focal length, non-pinhole K, zero size, NaN, an unknown
            distortion model with non-zero coefficients, or a known model with the wrong coefficient count.
    """
    K = _floats(msg.k, "CameraInfo.k", 9).reshape(3, 3)
    _check_K(K, "CameraInfo.k")
    width, height = int(msg.width), int(msg.height)
    D = _floats(msg.d, "CameraInfo.d")
    model = str(msg.distortion_model)
    if np.any(D != 0):
        if model not in DISTORTION_MODELS:
            raise AdapterError(
                "CameraInfo.distortion_model",
                f"unknown model {model!r} with non-zero coefficients (known: {', '.join(DISTORTION_MODELS)})",
            )
        if D.size not in DISTORTION_MODELS[model]:
            raise AdapterError("CameraInfo.d", f"{model} expects {DISTORTION_MODELS[model]} coefficients, got {D.size}")
    if require_pinhole and np.any(D != 0):
        raise AdapterError("CameraInfo.d", f"non-zero {model} distortion {D.tolist()}; a rectified image is required")
    K = K.copy()
    roi = getattr(msg, "roi", None)
    if roi is not None and int(roi.width) > 0 and int(roi.height) > 0:
        if int(roi.x_offset) + int(roi.width) > width or int(roi.y_offset) + int(roi.height) > height:
            raise AdapterError("CameraInfo.roi", f"ROI exceeds the {width}x{height} sensor")
        K[0, 2] -= int(roi.x_offset)
        K[1, 2] -= int(roi.y_offset)
        width, height = int(roi.width), int(roi.height)
    bx, by = max(int(getattr(msg, "binning_x", 0)), 1), max(int(getattr(msg, "binning_y", 0)), 1)
    if bx > 1 or by > 1:
        K[0] /= bx
        K[1] /= by
        width, height = width // bx, height // by
    if width <= 0 or height <= 0:
        raise AdapterError("CameraInfo.width/height", f"image size {width}x{height} must be positive")
    frame_id = str(getattr(getattr(msg, "header", None), "frame_id", ""))
    return CameraIntrinsics(K=K, width=width, height=height, distortion_model=model, D=D, frame_id=frame_id)


def camera_info_to_K(msg: Any) -> np.ndarray:
    """Return the (3, 3) float64 K of a CameraInfo, validated as in ``camera_info_to_intrinsics``."""
    return camera_info_to_intrinsics(msg).K


@guard("K")
def make_camera_info(
    K: np.ndarray,
    width: int,
    height: int,
    *,
    D: np.ndarray | None = None,
    distortion_model: str = "plumb_bob",
    stamp: StampLike = None,
    frame_id: str = "",
    msg_type: Any = None,
) -> Any:
    """Build a CameraInfo for a pinhole camera: R = I, P = [K | 0], D zeros(5) unless given.

    Args:
        K: (3, 3) intrinsics (or 9 values).
        width: Image width in pixels.
        height: Image height in pixels.
        D: Distortion coefficients for ``distortion_model``.
        distortion_model: e.g. ``plumb_bob``.
        stamp: None, seconds, or a Time message.
        frame_id: Optical frame.
        msg_type: None (rclpy), a CameraInfo class, or a rosbags typestore.
    """
    K = _floats(K, "K", 9).reshape(3, 3)
    _check_K(K, "K")
    if int(width) <= 0 or int(height) <= 0:
        raise AdapterError("width/height", f"image size {width}x{height} must be positive")
    D = np.zeros(5) if D is None else _floats(D, "D")
    if np.any(D != 0) and distortion_model in DISTORTION_MODELS and D.size not in DISTORTION_MODELS[distortion_model]:
        raise AdapterError("D", f"{distortion_model} expects {DISTORTION_MODELS[distortion_model]} coefficients")
    cls = resolve(msg_type, "sensor_msgs/msg/CameraInfo")
    roi_cls = related(cls, "sensor_msgs/msg/RegionOfInterest")
    P = np.zeros((3, 4))
    P[:, :3] = K
    return cls(
        header=header_for(cls, stamp, frame_id),
        height=int(height),
        width=int(width),
        distortion_model=str(distortion_model),
        d=D,
        k=K.reshape(-1).copy(),
        r=np.eye(3).reshape(-1),
        p=P.reshape(-1),
        binning_x=0,
        binning_y=0,
        roi=roi_cls(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
    )
