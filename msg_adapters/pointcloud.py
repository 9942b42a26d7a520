"""sensor_msgs/PointCloud2 <-> numpy: the occupied-voxel cloud of docs/interfaces.md and a generic reader."""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from gem_occ_ros.labels import label_colors
from msg_adapters._msg import as_uint8, bytes_field, guard, related, resolve
from msg_adapters.errors import AdapterError
from msg_adapters.time import StampLike, header_for

__all__ = [
    "DATATYPES",
    "VOXEL_DTYPE",
    "array_to_pointcloud2",
    "label_rgb",
    "pack_rgb",
    "pointcloud2_dtype",
    "pointcloud2_to_array",
    "pointcloud2_to_voxels",
    "pointcloud2_to_xyz",
    "unpack_rgb",
    "voxels_to_pointcloud2",
]

DATATYPES: dict[int, str] = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
"""sensor_msgs/PointField datatype constants (INT8=1 ... FLOAT64=8) -> numpy base type."""
_CODES = {v: k for k, v in DATATYPES.items()}

VOXEL_DTYPE = np.dtype(
    {
        "names": ["x", "y", "z", "rgb", "label", "p_occ"],
        "formats": ["=f4", "=f4", "=f4", "=f4", "u1", "=f4"],
        # p_occ is kept 4-byte aligned (3 padding bytes after label) so consumers can read it in place.
        "offsets": [0, 4, 8, 12, 16, 20],
        "itemsize": 24,
    }
)
"""Point layout of ``gem_occ/occupied_voxels`` (docs/interfaces.md): x, y, z, rgb (float32), label (uint8), p_occ
(float32)."""

_HOST_BIG = sys.byteorder == "big"
_SKIPPED_NAMES = ("", "_")  # PCL pads with unnamed / "_" fields; they carry no data


@guard("rgb")
def pack_rgb(rgb: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 RGB -> (N,) float32 holding the bits of uint32 0x00RRGGBB, as RViz reads the ``rgb`` field."""
    rgb = np.asarray(rgb, dtype=np.uint8)
    packed = (rgb[..., 0].astype(np.uint32) << 16) | (rgb[..., 1].astype(np.uint32) << 8) | rgb[..., 2]
    return packed.astype(np.uint32).view(np.float32)


@guard("rgb")
def unpack_rgb(packed: np.ndarray) -> np.ndarray:
    """(N,) float32 packed colours -> (N, 3) uint8 RGB (bit-exact inverse of ``pack_rgb``)."""
    u = np.ascontiguousarray(packed, dtype=np.float32).view(np.uint32)
    return np.stack([(u >> 16) & 0xFF, (u >> 8) & 0xFF, u & 0xFF], axis=-1).astype(np.uint8)


_PACKED_BY_LABEL: np.ndarray | None = None


@guard("labels")
def label_rgb(labels: np.ndarray) -> np.ndarray:
    """Packed float32 class colours of label ids 0..255 (colours from ``gem_occ_ros.labels.label_colors``)."""
    global _PACKED_BY_LABEL
    if _PACKED_BY_LABEL is None:
        # A 256-entry table built from label_colors (the one colour source) makes colouring a single gather.
        _PACKED_BY_LABEL = pack_rgb(label_colors(np.arange(256)))
    labels = np.asarray(labels)
    if labels.size and (labels.min() < 0 or labels.max() > 255):
        raise AdapterError("labels", "values outside [0, 255]")
    return _PACKED_BY_LABEL[labels.astype(np.uint8, copy=False)]


@guard("PointCloud2.fields")
def pointcloud2_dtype(msg: Any) -> np.dtype:
    """Structured dtype (itemsize = point_step, message byte order) of a PointCloud2's fields."""
    point_step = int(msg.point_step)
    order = ">" if msg.is_bigendian else "<"
    names: list[str] = []
    formats: list[Any] = []
    offsets: list[int] = []
    for f in msg.fields:
        name, datatype, offset, count = str(f.name), int(f.datatype), int(f.offset), int(f.count)
        if name in _SKIPPED_NAMES:
            continue
        if name in names:
            raise AdapterError(f"PointCloud2.fields[{name}]", "appears twice")
        if datatype not in DATATYPES:
            raise AdapterError(f"PointCloud2.fields[{name}].datatype", f"unknown datatype {datatype}")
        base = np.dtype(order + DATATYPES[datatype])
        count = max(count, 1)  # count 0 is seen in the wild and means 1
        if offset < 0 or offset + base.itemsize * count > point_step:
            raise AdapterError(
                f"PointCloud2.fields[{name}].offset",
                f"{offset} + {base.itemsize * count} exceeds point_step {point_step}",
            )
        names.append(name)
        formats.append(base if count == 1 else (base, (count,)))
        offsets.append(offset)
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": point_step})


def _native(dtype: np.dtype) -> np.dtype:
    return dtype.newbyteorder("=")


@guard("PointCloud2")
def pointcloud2_to_array(msg: Any) -> np.ndarray:
    """Return the points of any PointCloud2 as a flat (height*width,) structured array in native byte order.

    Honours point_step, row_step (row padding), is_bigendian and field offsets. The result may be a view of
    ``msg.data`` (little-endian, unpadded); unnamed padding fields are dropped from the dtype.
    """
    dtype = pointcloud2_dtype(msg)
    height, width = int(msg.height), int(msg.width)
    point_step, row_step = int(msg.point_step), int(msg.row_step)
    if height < 0 or width < 0:
        raise AdapterError("PointCloud2.height/width", f"negative size {height}x{width}")
    if point_step <= 0:
        raise AdapterError("PointCloud2.point_step", f"must be > 0, got {point_step}")
    if height > 0 and row_step < width * point_step:
        raise AdapterError("PointCloud2.row_step", f"{row_step} < width*point_step = {width}*{point_step}")
    buf = as_uint8(msg.data, "PointCloud2.data")
    if buf.size != row_step * height:
        raise AdapterError(
            "PointCloud2.data",
            f"{buf.size} bytes, expected row_step*height = {row_step}*{height} = {row_step * height}",
        )
    if height * width == 0:
        return np.zeros(0, dtype=_native(dtype))
    arr = np.ndarray((height, width), dtype=dtype, buffer=buf, strides=(row_step, point_step)).reshape(-1)
    return arr if dtype.isnative else arr.astype(_native(dtype))


def _require(arr: np.ndarray, names: tuple[str, ...], kinds: str) -> None:
    fields = arr.dtype.fields
    for name in names:
        if fields is None or name not in fields:
            raise AdapterError(
                f"PointCloud2.fields[{name}]", f"missing (fields present: {', '.join(fields or ()) or 'none'})"
            )
        if fields[name][0].kind not in kinds or fields[name][0].shape:
            raise AdapterError(f"PointCloud2.fields[{name}].datatype", f"unsupported type {fields[name][0]}")


@guard("PointCloud2")
def pointcloud2_to_xyz(msg: Any, *, skip_nans: bool = True) -> np.ndarray:
    """Return (N, 3) float32 x, y, z of any cloud with FLOAT32 (or FLOAT64) x, y, z fields.

    Args:
        msg: sensor_msgs/PointCloud2 (rclpy or rosbags).
        skip_nans: Drop points with a non-finite coordinate (clouds with is_dense=False carry them; dense clouds
            are checked as well since it costs well under a millisecond per 100k points).
    """
    arr = pointcloud2_to_array(msg)
    _require(arr, ("x", "y", "z"), "f")
    xyz = np.empty((arr.shape[0], 3), dtype=np.float32)
    xyz[:, 0], xyz[:, 1], xyz[:, 2] = arr["x"], arr["y"], arr["z"]
    if skip_nans:
        # Per-column tests: np.isfinite(xyz).all(axis=1) is ~10x slower on (N, 3).
        finite = np.isfinite(xyz[:, 0]) & np.isfinite(xyz[:, 1]) & np.isfinite(xyz[:, 2])
        if not finite.all():
            xyz = xyz[finite]
    return xyz


@guard("PointCloud2")
def pointcloud2_to_voxels(msg: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of ``voxels_to_pointcloud2``: return (xyz (N, 3) float32, label (N,) uint8, p_occ (N,) float32)."""
    arr = pointcloud2_to_array(msg)
    _require(arr, ("x", "y", "z", "p_occ"), "f")
    _require(arr, ("label",), "iu")
    label = arr["label"]
    if label.size and (label.min() < 0 or label.max() > 255):
        raise AdapterError("PointCloud2.fields[label]", "values outside [0, 255]")
    xyz = np.empty((arr.shape[0], 3), dtype=np.float32)
    xyz[:, 0], xyz[:, 1], xyz[:, 2] = arr["x"], arr["y"], arr["z"]
    return xyz, label.astype(np.uint8), arr["p_occ"].astype(np.float32)


def _fields_of(dtype: np.dtype, field_cls: type) -> list[Any]:
    out: list[Any] = []
    fields, names = dtype.fields, dtype.names
    if fields is None or names is None:
        return out
    for name in names:
        sub, offset = fields[name][:2]
        base, count = (sub.base, int(np.prod(sub.shape))) if sub.shape else (sub, 1)
        code = _CODES.get(base.kind + str(base.itemsize))
        if code is None:
            raise AdapterError(f"array[{name}]", f"dtype {base} has no PointField datatype")
        out.append(field_cls(name=name, offset=int(offset), datatype=code, count=count))
    return out


@guard("array")
def array_to_pointcloud2(
    points: np.ndarray,
    *,
    stamp: StampLike = None,
    frame_id: str = "",
    is_dense: bool | None = None,
    msg_type: Any = None,
) -> Any:
    """Build an unorganized (height 1) PointCloud2 from a 1-D structured array; its dtype gives the fields.

    Args:
        points: (N,) structured array; field offsets and itemsize are kept as point layout.
        stamp: None, seconds, or a Time message.
        frame_id: Header frame.
        is_dense: Defaults to "x, y, z (if present) are all finite".
        msg_type: None (rclpy ``sensor_msgs.msg.PointCloud2``), a PointCloud2 class, or a rosbags typestore.
    """
    points = np.asarray(points)
    names, given = points.dtype.names, points.dtype.fields
    if names is None or given is None or points.ndim != 1:
        raise AdapterError("array", f"expected a 1-D structured array, got shape {points.shape} dtype {points.dtype}")
    native = np.dtype(
        {
            "names": list(names),
            "formats": [given[n][0].newbyteorder("=") for n in names],
            "offsets": [given[n][1] for n in names],
            "itemsize": points.dtype.itemsize,
        }
    )
    if points.dtype != native:
        points = points.astype(native)
    cls = resolve(msg_type, "sensor_msgs/msg/PointCloud2")
    fields = _fields_of(native, related(cls, "sensor_msgs/msg/PointField"))
    if is_dense is None:
        coords = [n for n in ("x", "y", "z") if n in names and given[n][0].kind == "f"]
        is_dense = all(bool(np.isfinite(points[n]).all()) for n in coords)
    n = int(points.shape[0])
    return cls(
        header=header_for(cls, stamp, frame_id),
        height=1,
        width=n,
        fields=fields,
        is_bigendian=_HOST_BIG,
        point_step=native.itemsize,
        row_step=native.itemsize * n,
        data=bytes_field(cls, points),
        is_dense=bool(is_dense),
    )


@guard("voxels")
def voxels_to_pointcloud2(
    xyz: np.ndarray,
    labels: np.ndarray,
    p_occ: np.ndarray,
    *,
    stamp: StampLike = None,
    frame_id: str = "",
    msg_type: Any = None,
) -> Any:
    """Build the ``gem_occ/occupied_voxels`` cloud: fields x, y, z, rgb (packed class colour), label, p_occ.

    Args:
        xyz: (N, 3) voxel centres in ``frame_id``, finite.
        labels: (N,) integer class ids 0..255 (colours from ``gem_occ_ros.labels``; ids outside 1..11 are black).
        p_occ: (N,) occupancy probabilities.
        stamp: None, seconds, or a Time message.
        frame_id: Map frame.
        msg_type: None (rclpy), a PointCloud2 class, or a rosbags typestore.
    """
    xyz = np.asarray(xyz)
    labels = np.asarray(labels)
    p_occ = np.asarray(p_occ)
    if xyz.ndim != 2 or xyz.shape[1] != 3 or xyz.dtype.kind not in "fiu":
        raise AdapterError("xyz", f"expected (N, 3) numbers, got shape {xyz.shape} dtype {xyz.dtype}")
    n = xyz.shape[0]
    if not np.isfinite(xyz).all():
        raise AdapterError("xyz", "contains NaN or inf")
    if labels.shape != (n,) or labels.dtype.kind not in "iu":
        raise AdapterError("labels", f"expected ({n},) integers, got shape {labels.shape} dtype {labels.dtype}")
    if n and (labels.min() < 0 or labels.max() > 255):
        raise AdapterError("labels", "values outside [0, 255]")
    if p_occ.shape != (n,) or p_occ.dtype.kind not in "fiu":
        raise AdapterError("p_occ", f"expected ({n},) numbers, got shape {p_occ.shape} dtype {p_occ.dtype}")
    points = np.zeros(n, dtype=VOXEL_DTYPE)  # zeros: padding bytes are deterministic on the wire
    points["x"], points["y"], points["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    points["rgb"] = label_rgb(labels)
    points["label"] = labels
    points["p_occ"] = p_occ
    return array_to_pointcloud2(points, stamp=stamp, frame_id=frame_id, is_dense=True, msg_type=msg_type)
