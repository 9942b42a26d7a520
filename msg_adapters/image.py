"""sensor_msgs/Image <-> numpy: zero-copy views where possible, row padding and byte order handled.

The readers ``image_to_rgb``, ``image_to_depth`` and ``image_to_labels`` also take a sensor_msgs/CompressedImage
(told apart by its fields: ``format`` and no ``encoding``) and hand it to ``msg_adapters.compressed``.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from msg_adapters._depth import metres_to_units, units_to_metres
from msg_adapters._msg import as_uint8, bytes_field, guard, resolve
from msg_adapters.compressed import compressed_to_depth, compressed_to_labels, compressed_to_rgb, is_compressed
from msg_adapters.errors import AdapterError
from msg_adapters.time import StampLike, header_for

__all__ = [
    "ENCODINGS",
    "depth_to_image",
    "image_to_depth",
    "image_to_labels",
    "image_to_ndarray",
    "image_to_rgb",
    "ndarray_to_image",
]

ENCODINGS: dict[str, tuple[str, int]] = {
    "rgb8": ("u1", 3),
    "bgr8": ("u1", 3),
    "rgba8": ("u1", 4),
    "bgra8": ("u1", 4),
    "mono8": ("u1", 1),
    "mono16": ("u2", 1),
    "8UC1": ("u1", 1),
    "8UC3": ("u1", 3),
    "8UC4": ("u1", 4),
    "8SC1": ("i1", 1),
    "16UC1": ("u2", 1),
    "16SC1": ("i2", 1),
    "32SC1": ("i4", 1),
    "32FC1": ("f4", 1),
    "64FC1": ("f8", 1),
}
"""Supported encodings: name -> (numpy base type, channels)."""

_BY_LOWER = {k.lower(): k for k in ENCODINGS}
_HOST_BIG = sys.byteorder == "big"


def _encoding(value: Any) -> str:
    if not isinstance(value, str):
        raise AdapterError("Image.encoding", f"expected str, got {type(value).__name__}")
    enc = value if value in ENCODINGS else _BY_LOWER.get(value.lower())
    if enc is None:
        raise AdapterError("Image.encoding", f"unsupported encoding {value!r} (supported: {', '.join(ENCODINGS)})")
    return enc


def _view(msg: Any) -> tuple[np.ndarray, str]:
    """(H, W, C) array over ``msg.data`` in the message's byte order, and the canonical encoding."""
    enc = _encoding(msg.encoding)
    base, channels = ENCODINGS[enc]
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    if height <= 0 or width <= 0:
        raise AdapterError("Image.height/width", f"empty image ({width}x{height})")
    dtype = np.dtype(base).newbyteorder(">" if msg.is_bigendian else "<")
    pixel = dtype.itemsize * channels
    if step < width * pixel:
        raise AdapterError("Image.step", f"{step} is less than width*bytes_per_pixel = {width}*{pixel} for {enc}")
    buf = as_uint8(msg.data, "Image.data")
    if buf.size != step * height:
        raise AdapterError("Image.data", f"{buf.size} bytes, expected step*height = {step}*{height} = {step * height}")
    # Strided view: row padding (step > width*pixel) is skipped without a copy.
    arr = np.ndarray((height, width, channels), dtype=dtype, buffer=buf, strides=(step, pixel, dtype.itemsize))
    return arr, enc


def _contiguous(arr: np.ndarray, *, copy: bool) -> np.ndarray:
    """C-contiguous result; copies when strided (padding, channel swaps) or when asked to."""
    if not arr.flags.c_contiguous:
        return np.ascontiguousarray(arr)
    return arr.copy() if copy else arr


def _channels(arr: np.ndarray, order: tuple[int, int, int]) -> np.ndarray:
    """New C-contiguous (H, W, 3) from the given source channels.

    One strided copy per channel is ~4x faster than np.ascontiguousarray over a reversed or sliced view,
    and fancy indexing would return a channel-major (non C-contiguous) array.
    """
    out = np.empty((*arr.shape[:2], 3), dtype=arr.dtype)
    for dst, src in enumerate(order):
        out[:, :, dst] = arr[:, :, src]
    return out


def _native(arr: np.ndarray) -> np.ndarray:
    return arr if arr.dtype.isnative else arr.astype(arr.dtype.newbyteorder("="))


@guard("Image")
def image_to_ndarray(msg: Any, *, copy: bool = False) -> np.ndarray:
    """Return the pixels of any supported encoding in native byte order.

    Args:
        msg: sensor_msgs/Image (rclpy or rosbags).
        copy: Return an owned, writable array. Otherwise the result may be a view sharing memory with
            ``msg.data`` (read-only when the data is bytes).

    Returns:
        (H, W) for one channel, else (H, W, C); dtype from the encoding (uint8, uint16, float32 ...).
    """
    arr, _ = _view(msg)
    out = _native(arr)
    fresh = out is not arr
    if out.shape[2] == 1:
        out = out[:, :, 0]
    return out.copy() if copy and not fresh else out


@guard("Image")
def image_to_rgb(msg: Any, *, copy: bool = False) -> np.ndarray:
    """Return a C-contiguous (H, W, 3) uint8 RGB image from rgb8, bgr8, rgba8, bgra8, mono8 or 8UC1.

    A CompressedImage (JPEG or PNG) is decoded to RGB. Zero-copy (a view of ``msg.data``) for unpadded rgb8
    unless ``copy``; every other case allocates.
    """
    if is_compressed(msg):
        return compressed_to_rgb(msg, copy=copy)
    arr, enc = _view(msg)
    if enc == "rgb8":
        return _contiguous(arr, copy=copy)
    if enc in ("bgr8", "bgra8"):
        return _channels(arr, (2, 1, 0))
    if enc == "rgba8":
        return _channels(arr, (0, 1, 2))
    if enc in ("mono8", "8UC1"):
        return _channels(arr, (0, 0, 0))
    raise AdapterError("Image.encoding", f"{enc} is not a colour image (expected rgb8, bgr8, rgba8, bgra8, mono8)")


@guard("Image")
def image_to_depth(msg: Any, *, depth_scale: float = 1000.0, copy: bool = False) -> np.ndarray:
    """Return a C-contiguous (H, W) float32 depth in metres; 0 and NaN (invalid) are preserved.

    Args:
        msg: An Image, 16UC1 / mono16 (integer units, by default millimetres) or 32FC1 / 64FC1 (metres); or an
            image_transport compressedDepth CompressedImage: a 12-byte ConfigHeader, then a 16-bit PNG holding
            16UC1 units, or for 32FC1 quantized inverse depth, ``depth = depthParam[0] / (value - depthParam[1])``
            with value 0 invalid (see ``msg_adapters.compressed``).
        depth_scale: Units per metre of 16-bit depth (REP 118 millimetres: 1000).
        copy: Force an owned array (32FC1 in native order is otherwise a zero-copy view).
    """
    if is_compressed(msg):
        return compressed_to_depth(msg, depth_scale=depth_scale)
    arr, enc = _view(msg)
    arr = arr[:, :, 0]
    if enc in ("16UC1", "mono16"):
        return units_to_metres(arr, depth_scale)
    if enc in ("32FC1", "64FC1"):
        # astype copies only when the type or byte order differs; otherwise a view of msg.data.
        out = arr.astype(np.float32, copy=False)
        return _contiguous(out, copy=copy and out is arr)
    raise AdapterError("Image.encoding", f"{enc} is not a depth image (expected 16UC1, mono16 or 32FC1)")


@guard("Image")
def image_to_labels(msg: Any, *, copy: bool = False) -> np.ndarray:
    """Return a C-contiguous (H, W) uint8 label image from mono8 / 8UC1 (zero-copy when unpadded).

    A CompressedImage must be a single-channel 8-bit PNG; a JPEG label image (lossy) is an AdapterError.
    """
    if is_compressed(msg):
        return compressed_to_labels(msg, copy=copy)
    arr, enc = _view(msg)
    if enc not in ("mono8", "8UC1"):
        raise AdapterError("Image.encoding", f"{enc} is not a label image (expected mono8 or 8UC1)")
    return _contiguous(arr[:, :, 0], copy=copy)


def _cast(arr: np.ndarray, dtype: np.dtype, enc: str) -> np.ndarray:
    if arr.dtype == dtype:
        return arr
    if dtype.kind == "f" and arr.dtype.kind in "fiub":
        return arr.astype(dtype)
    if dtype.kind in "iu" and arr.dtype.kind in "iub":
        info = np.iinfo(dtype)
        if arr.size and (arr.min() < info.min or arr.max() > info.max):
            raise AdapterError("array", f"values outside [{info.min}, {info.max}] for {enc}")
        return arr.astype(dtype)
    raise AdapterError("array", f"dtype {arr.dtype} cannot be stored as {enc} ({dtype})")


@guard("array")
def ndarray_to_image(
    arr: np.ndarray,
    encoding: str,
    *,
    stamp: StampLike = None,
    frame_id: str = "",
    msg_type: Any = None,
) -> Any:
    """Build a sensor_msgs/Image (unpadded, host byte order) from an array.

    Args:
        arr: (H, W) or (H, W, 1) for one-channel encodings, (H, W, C) otherwise. Integer arrays are range-checked
            and cast; float arrays are cast for float encodings.
        encoding: One of ``ENCODINGS``. Channel order is taken as given (rgb8 data must be RGB).
        stamp: None, seconds, or a Time message.
        frame_id: Header frame.
        msg_type: None (rclpy ``sensor_msgs.msg.Image``), an Image class (e.g. a rosbags typestore's), or a
            rosbags typestore.
    """
    enc = _encoding(encoding)
    base, channels = ENCODINGS[enc]
    arr = np.asarray(arr)
    if arr.ndim == 2 and channels == 1:
        arr = arr[:, :, None]
    if arr.ndim != 3 or arr.shape[2] != channels or arr.shape[0] == 0 or arr.shape[1] == 0:
        want = "(H, W)" if channels == 1 else f"(H, W, {channels})"
        raise AdapterError("array", f"shape {arr.shape} does not fit {enc}; expected non-empty {want}")
    data = _cast(arr, np.dtype(base), enc)
    cls = resolve(msg_type, "sensor_msgs/msg/Image")
    height, width = data.shape[:2]
    return cls(
        header=header_for(cls, stamp, frame_id),
        height=height,
        width=width,
        encoding=enc,
        is_bigendian=int(_HOST_BIG),
        step=width * channels * data.dtype.itemsize,
        data=bytes_field(cls, data),
    )


@guard("depth")
def depth_to_image(
    depth: np.ndarray,
    *,
    encoding: str = "32FC1",
    units_per_metre: float = 1000.0,
    stamp: StampLike = None,
    frame_id: str = "",
    msg_type: Any = None,
) -> Any:
    """Build a depth Image from (H, W) metres: 32FC1 as is, or 16UC1 rounded to ``1/units_per_metre``.

    For 16UC1, invalid depth (non-finite or <= 0) becomes 0; depth beyond 65535 units raises AdapterError.
    """
    depth = np.asarray(depth)
    if depth.ndim != 2 or depth.dtype.kind not in "fiu":
        raise AdapterError("depth", f"expected a (H, W) numeric array, got shape {depth.shape} dtype {depth.dtype}")
    enc = _encoding(encoding)
    if enc == "32FC1":
        return ndarray_to_image(depth.astype(np.float32), enc, stamp=stamp, frame_id=frame_id, msg_type=msg_type)
    if enc != "16UC1":
        raise AdapterError("encoding", f"depth images are 32FC1 or 16UC1, got {enc}")
    units = metres_to_units(depth, units_per_metre, field="units_per_metre")
    return ndarray_to_image(units, enc, stamp=stamp, frame_id=frame_id, msg_type=msg_type)
