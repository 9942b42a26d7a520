"""The box room's regions on an occupancy grid, shared by the grid's core and live-node tests.

The room (``gem_occ_ros.data.box_room.BoxRoom``) is [0, 5] x [0, 4] x [0, 2.6] with a furniture block
[3.4, 4.4] x [0.6, 1.6] x [0, 0.8].
"""

from __future__ import annotations

import numpy as np

from gem_occ_ros.data.box_room import BoxRoom
from gem_occ_ros.occupancy_grid import GRID_OCCUPIED, Grid2D

ROOM = BoxRoom()


def regions(g: Grid2D) -> dict[str, np.ndarray]:
    """(ny, nx) masks by the room's geometry: inside the walls, the block, open floor (15 cm clear of walls and
    block), outside (10 cm beyond the walls)."""
    X, Y = g.centres()
    b0, b1 = np.array(ROOM.block_min), np.array(ROOM.block_max)
    block = (b0[0] < X) & (b1[0] > X) & (b0[1] < Y) & (b1[1] > Y)
    near_block = (b0[0] - 0.15 < X) & (b1[0] + 0.15 > X) & (b0[1] - 0.15 < Y) & (b1[1] + 0.15 > Y)
    return {
        "inside": (X > 0.0) & (X < 5.0) & (Y > 0.0) & (Y < 4.0),
        "block": block,
        "open": (X > 0.15) & (X < 4.85) & (Y > 0.15) & (Y < 3.85) & ~near_block,
        "outside": (X < -0.1) | (X > 5.1) | (Y < -0.1) | (Y > 4.1),
    }


def wall_rows_blocked(g: Grid2D) -> float:
    """Share of the lines across a wall (one per cell along it) holding a 100 within a cell of the wall."""
    X, Y = g.centres()
    res = g.resolution
    hits = []
    for axis, at, along in ((0, 0.0, (0.1, 3.9)), (0, 5.0, (0.1, 3.9)), (1, 0.0, (0.1, 4.9)), (1, 4.0, (0.1, 4.9))):
        across, other = (X, Y) if axis == 0 else (Y, X)
        near = (np.abs(across - at) < res) & (other > along[0]) & (other < along[1])
        lines = np.floor(other[near] / res).astype(int)
        blocked = g.data[near] == GRID_OCCUPIED
        hits += [blocked[lines == k].any() for k in np.unique(lines)]
    return float(np.mean(hits))
