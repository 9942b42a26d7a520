"""nav_msgs/OccupancyGrid <-> :class:`~gem_occ_ros.occupancy_grid.Grid2D` (the ``gem_occ/occupancy_grid`` topic)."""

from __future__ import annotations

import array
from typing import Any

import numpy as np

from gem_occ_ros.occupancy_grid import GRID_OCCUPIED, GRID_UNKNOWN, Grid2D
from msg_adapters._msg import guard, is_rosbags, related, resolve
from msg_adapters.errors import AdapterError
from msg_adapters.time import header_for, ns_to_stamp

__all__ = ["occupancy_grid_msg", "occupancy_grid_to_array"]

_ORIGIN_TOL = 1e-6
"""Largest |q - identity| component of an origin orientation read as unrotated (the grids here are never rotated)."""


def _check_values(data: np.ndarray, field: str) -> None:
    if data.size and (int(data.min()) < GRID_UNKNOWN or int(data.max()) > GRID_OCCUPIED):
        raise AdapterError(field, f"values outside [{GRID_UNKNOWN}, {GRID_OCCUPIED}]")


@guard("grid")
def occupancy_grid_msg(grid: Grid2D, *, stamp_ns: int, frame_id: str, msg_type: Any = None) -> Any:
    """Build a nav_msgs/OccupancyGrid of ``grid``: origin (x, y, z) unrotated, data row-major with row = y.

    Args:
        grid: The grid (values -1, 0..100).
        stamp_ns: Stamp of the header and of ``info.map_load_time`` (integer nanoseconds).
        frame_id: Map frame.
        msg_type: None (rclpy), an OccupancyGrid class, or a rosbags typestore.
    """
    data = np.asarray(grid.data)
    if data.ndim != 2 or data.dtype != np.int8:
        raise AdapterError("grid.data", f"expected (ny, nx) int8, got shape {data.shape} dtype {data.dtype}")
    _check_values(data, "grid.data")
    if not (np.isfinite(grid.resolution) and grid.resolution > 0):
        raise AdapterError("grid.resolution", f"must be positive, got {grid.resolution}")
    x0, y0, z0 = (float(v) for v in (*grid.origin, grid.z))
    if not all(np.isfinite((x0, y0, z0))):
        raise AdapterError("grid.origin", f"contains NaN or inf: {(x0, y0, z0)}")
    cls = resolve(msg_type, "nav_msgs/msg/OccupancyGrid")
    time_cls = related(cls, "builtin_interfaces/msg/Time")
    header = header_for(cls, ns_to_stamp(stamp_ns, time_cls), frame_id)
    info_cls = related(cls, "nav_msgs/msg/MapMetaData")
    pose_cls = related(info_cls, "geometry_msgs/msg/Pose")
    origin = pose_cls(
        position=related(pose_cls, "geometry_msgs/msg/Point")(x=x0, y=y0, z=z0),
        orientation=related(pose_cls, "geometry_msgs/msg/Quaternion")(x=0.0, y=0.0, z=0.0, w=1.0),
    )
    info = info_cls(
        map_load_time=ns_to_stamp(stamp_ns, time_cls),
        resolution=float(grid.resolution),
        width=int(data.shape[1]),
        height=int(data.shape[0]),
        origin=origin,
    )
    flat = np.ascontiguousarray(data).reshape(-1)
    if is_rosbags(cls):
        values: Any = flat.copy()  # rosbags' serializer wants an int8 ndarray
    else:
        values = array.array("b")  # rclpy's int8[] takes an array('b') without converting element by element
        values.frombytes(flat.tobytes())
    return cls(header=header, info=info, data=values)


@guard("OccupancyGrid")
def occupancy_grid_to_array(msg: Any) -> Grid2D:
    """The :class:`Grid2D` of a nav_msgs/OccupancyGrid: data (height, width) int8, origin x, y, z.

    Raises:
        AdapterError: the data length is not width x height, a value is outside -1..100, or the origin is rotated.
    """
    info = msg.info
    w, h = int(info.width), int(info.height)
    raw = msg.data
    if isinstance(raw, np.ndarray) and raw.dtype != np.int8:
        raise AdapterError("OccupancyGrid.data", f"expected int8 values, got dtype {raw.dtype}")
    # rclpy gives an array('b'), rosbags an int8 ndarray; a list is a hand-built message.
    flat = np.frombuffer(raw, dtype=np.int8) if isinstance(raw, array.array) else np.asarray(raw, dtype=np.int8)
    flat = flat.reshape(-1)
    if flat.size != w * h:
        raise AdapterError("OccupancyGrid.data", f"expected {w} x {h} = {w * h} values, got {flat.size}")
    data = flat.reshape(h, w).copy()
    _check_values(data, "OccupancyGrid.data")
    q, p = info.origin.orientation, info.origin.position
    if max(abs(float(q.x)), abs(float(q.y)), abs(float(q.z)), abs(abs(float(q.w)) - 1.0)) > _ORIGIN_TOL:
        raise AdapterError("OccupancyGrid.info.origin.orientation", "a rotated grid origin is not supported")
    return Grid2D(data=data, origin=(float(p.x), float(p.y)), resolution=float(info.resolution), z=float(p.z))
