"""msg_adapters.occupancy_grid: Grid2D <-> nav_msgs/OccupancyGrid, rclpy and rosbags alike."""

from __future__ import annotations

import numpy as np
import pytest

import msg_adapters as ma
from gem_occ_ros.occupancy_grid import Grid2D

GRID = Grid2D(
    data=np.array([[0, 100, -1], [-1, 0, 100]], np.int8), origin=(1.5, -2.25), resolution=0.05, z=0.1
)  # fmt: skip
STAMP_NS = 12 * 10**9 + 345


def check(msg, *, resolution_tol: float = 0.0) -> None:
    assert msg.header.frame_id == "map"
    assert ma.stamp_to_ns(msg.header.stamp) == STAMP_NS == ma.stamp_to_ns(msg.info.map_load_time)
    assert (msg.info.width, msg.info.height) == (3, 2)
    o = msg.info.origin
    assert (o.position.x, o.position.y, o.position.z) == (1.5, -2.25, 0.1)
    assert (o.orientation.x, o.orientation.y, o.orientation.z, o.orientation.w) == (0.0, 0.0, 0.0, 1.0)
    assert list(msg.data) == [0, 100, -1, -1, 0, 100]  # row-major, row = y
    back = ma.occupancy_grid_to_array(msg)
    np.testing.assert_array_equal(back.data, GRID.data)
    assert back.data.dtype == np.int8 and back.origin == GRID.origin and back.z == GRID.z
    assert abs(back.resolution - GRID.resolution) <= resolution_tol


def test_rclpy_message_round_trip():
    pytest.importorskip("nav_msgs")
    msg = ma.occupancy_grid_msg(GRID, stamp_ns=STAMP_NS, frame_id="map")
    assert type(msg).__module__.startswith("nav_msgs.msg")
    check(msg, resolution_tol=1e-8)  # the message holds a float32


def test_rosbags_message_round_trip_through_cdr():
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    msg = ma.occupancy_grid_msg(GRID, stamp_ns=STAMP_NS, frame_id="map", msg_type=ts)
    check(msg, resolution_tol=1e-8)
    raw = ts.serialize_cdr(msg, "nav_msgs/msg/OccupancyGrid")
    check(ts.deserialize_cdr(raw, "nav_msgs/msg/OccupancyGrid"), resolution_tol=1e-8)
    cls = ts.types["nav_msgs/msg/OccupancyGrid"]
    assert isinstance(ma.occupancy_grid_msg(GRID, stamp_ns=STAMP_NS, frame_id="map", msg_type=cls), cls)


def test_bad_grids_are_refused_naming_the_field():
    bad = [
        (Grid2D(GRID.data.astype(np.int16), (0.0, 0.0), 0.05, 0.0), "grid.data"),
        (Grid2D(np.array([[0, 101]], np.int8), (0.0, 0.0), 0.05, 0.0), "grid.data"),
        (Grid2D(np.array([[0, -2]], np.int8), (0.0, 0.0), 0.05, 0.0), "grid.data"),
        (Grid2D(GRID.data, (0.0, 0.0), 0.0, 0.0), "grid.resolution"),
        (Grid2D(GRID.data, (float("nan"), 0.0), 0.05, 0.0), "grid.origin"),
    ]
    for grid, field in bad:
        with pytest.raises(ma.AdapterError, match=field):
            ma.occupancy_grid_msg(grid, stamp_ns=0, frame_id="map")


def test_reader_refuses_bad_messages_and_reads_hand_built_ones():
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    msg = ma.occupancy_grid_msg(GRID, stamp_ns=STAMP_NS, frame_id="map", msg_type=ts)
    msg.data = [0, 100, -1, -1, 0, 100]  # a list, as a hand-built message has
    np.testing.assert_array_equal(ma.occupancy_grid_to_array(msg).data, GRID.data)
    msg.data = np.zeros(5, np.int8)
    with pytest.raises(ma.AdapterError, match="3 x 2"):
        ma.occupancy_grid_to_array(msg)
    msg.data = np.zeros(6, np.uint8)
    with pytest.raises(ma.AdapterError, match="int8"):
        ma.occupancy_grid_to_array(msg)
    msg.data = np.array([0, 100, -1, -1, 0, 120], np.int8)
    with pytest.raises(ma.AdapterError, match="outside"):
        ma.occupancy_grid_to_array(msg)
    msg.data = GRID.data.ravel().copy()
    msg.info.origin.orientation.z, msg.info.origin.orientation.w = 0.7071068, 0.7071068
    with pytest.raises(ma.AdapterError, match="rotated"):
        ma.occupancy_grid_to_array(msg)
