"""gem_occ_node publishes gem_occ/occupancy_grid: received over DDS, checked against the box room's geometry.

The node is a real process (test/conftest.py: localhost, the run's own domain, the repo's Fast DDS profile); the
inputs are the analytic box room of ``gem_occ_ros.ros.feed``, published reliably.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from grid_regions import regions, wall_rows_blocked
from nav_msgs.msg import OccupancyGrid

import msg_adapters as ma
from gem_occ_ros.config import MapperConfig
from gem_occ_ros.occupancy_grid import GRID_FREE, GRID_OCCUPIED, GRID_UNKNOWN
from gem_occ_ros.ros.feed import BoxRoom
from gem_occ_ros.ros.qos import grid_qos

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROOM = BoxRoom(width=160, height=120)
N = 16


class Grids:
    """The grids one transient-local subscription of ``node`` received, newest last."""

    def __init__(self, node) -> None:
        self._lock = threading.Lock()
        self.received: list[OccupancyGrid] = []
        node.create_subscription(OccupancyGrid, "gem_occ/occupancy_grid", self._on_grid, grid_qos())

    def _on_grid(self, msg: OccupancyGrid) -> None:
        with self._lock:
            self.received.append(msg)

    def latest(self) -> OccupancyGrid | None:
        with self._lock:
            return self.received[-1] if self.received else None


def test_grid_has_walls_and_block_as_obstacles_and_the_seen_floor_free(start_node, client, write_params, tmp_path):
    params = write_params(
        tmp_path / "p.yaml",
        MapperConfig(),
        publish_rate=2.0,
        node__queue_size=50,  # every frame is mapped
        node__input_reliability="reliable",
        node__grid_scope="map",
        node__grid_min_z=0.1,
        node__grid_max_z=1.2,  # below the camera (1.3 m), which sees little above itself
    )
    node = start_node(params)
    client.wait_for_node()
    grids = Grids(client.node)
    for i in range(N):
        client.publish_frame(ROOM.observation(i, N))
        time.sleep(0.1)
    client.wait_for(lambda: client.diag("integrated") >= N, 120, what=f"{N} integrated frames")
    assert client.diag("dropped") == 0, client.diagnostics

    # The grid published after the last frame carries its stamp.
    last = ma.sec_to_stamp(ROOM.observation(N - 1, N).stamp)

    def newest_is_last_frame() -> bool:
        msg = grids.latest()
        return msg is not None and ma.stamp_to_ns(msg.header.stamp) == ma.stamp_to_ns(last)

    client.wait_for(newest_is_last_frame, 60, what="an occupancy grid stamped with the last frame")
    msg = grids.latest()
    assert msg is not None and msg.header.frame_id == "map"
    g = ma.occupancy_grid_to_array(msg)
    assert abs(g.resolution - 0.05) < 1e-6 and abs(g.z - 0.1) < 1e-6
    assert set(np.unique(g.data).tolist()) <= {GRID_UNKNOWN, GRID_FREE, GRID_OCCUPIED}
    r = regions(g)
    # The whole map's scope: the room and its walls are on the grid.
    X, Y = g.centres()
    assert X.min() < 0.0 and X.max() > 5.0 and Y.min() < 0.0 and Y.max() > 4.0
    # Obstacles: every line across a wall is blocked, the block (its top at 0.8 m is in the band) everywhere.
    assert wall_rows_blocked(g) == 1.0
    assert (g.data[r["block"]] == GRID_OCCUPIED).all()
    # Free: a good share of the open floor, and never a wall, the block or outside the room.
    assert (g.data[r["open"]] == GRID_FREE).mean() > 0.3
    assert not (g.data[r["open"]] == GRID_OCCUPIED).any()
    assert not (g.data[~r["inside"] | r["block"]] == GRID_FREE).any()
    assert (g.data[r["outside"]] == GRID_UNKNOWN).all()

    # Transient local: a subscriber that comes later gets the last grid without waiting for a new one.
    late = Grids(client.node)
    client.wait_for(lambda: late.latest() is not None, 20, what="the latched grid for a late subscriber")
    late_msg = late.latest()
    assert late_msg is not None
    np.testing.assert_array_equal(ma.occupancy_grid_to_array(late_msg).data, g.data)
    assert node.stop() == 0, node.output()[-3000:]
