"""The 2D occupancy grid of ``gem_occ/occupancy_grid``: the 3D map projected over a height band (no ROS here).

Each grid cell is a column of the band ``[min_z, max_z]``, sampled as the dense box query samples the map
(cubic cells of the grid's resolution, ``nz = ceil((max_z - min_z) / resolution)`` of them per column). A band
cell is OCCUPIED when the box query says so or when it lies within half a cell (in x and y) of the centre of a
Gaussian that is OCCUPIED at its own centre: a surface reads OCCUPIED only within about two centimetres (the
Gaussians' width), so a table top or a wall half-way between two cell centres of a 5 cm grid is missed by the
cell centres, never by its own Gaussians (obstacles grow by at most half a cell). The column's value follows
the rule the box query uses to reduce a coarse cell from its sub-cells (``mapper.box_sample_resolution``),
with the column as the coarse cell:

- ``100`` (:data:`GRID_OCCUPIED`) if any band cell is OCCUPIED: one surface anywhere between the band's bottom
  and top blocks a robot of that height, however much of the column is seen free;
- ``0`` (:data:`GRID_FREE`) if no band cell is OCCUPIED and at least half of them are FREE;
- ``-1`` (:data:`GRID_UNKNOWN`) otherwise.

Why half and not every cell: the free-space cache holds what the cameras saw in front of each measured
surface, less a margin of a few sigma of the depth noise before each hit, so the band cells just above the
floor and just in front of walls stay unknown in plain view, and a rule asking for every band cell reads a
well-seen room partly unknown. Half the band seen free means the column was observed over most of its
height; a column seen at its edge only (the border of the view, the floor right under the camera) stays
unknown, for the planner's ``allow_unknown`` to decide. Where it matters the rule is cautious: one OCCUPIED
cell outweighs any number of free ones. What it cannot see is an obstacle that no camera ever saw, filling
less than half of a column otherwise seen free. Choose a band the cameras observe: band
cells above or below every camera's field of view count against free.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from gem_occ_ros.errors import InputError
from gem_occ_ros.labels import STATE_FREE, STATE_OCCUPIED
from gem_occ_ros.types import QueryResult

__all__ = ["GRID_FREE", "GRID_OCCUPIED", "GRID_UNKNOWN", "BandMap", "Grid2D", "project_band"]

GRID_OCCUPIED = 100
"""Grid value of a column whose band holds an obstacle (nav_msgs/OccupancyGrid's certain occupancy)."""
GRID_FREE = 0
"""Grid value of a column whose band is observed free."""
GRID_UNKNOWN = -1
"""Grid value of a column not observed enough to tell."""


class BandMap(Protocol):
    """The queries a projection asks of the map (a ``Mapper`` answers them)."""

    def query(self, points: np.ndarray) -> QueryResult:
        """State (and more) at (N, 3) map-frame points."""
        ...

    def query_box(
        self, bbox_min: np.ndarray, bbox_max: np.ndarray, resolution: float
    ) -> tuple[tuple[int, int, int], QueryResult]:
        """((nx, ny, nz), result): cell (i, j, k) at bbox_min + (idx + 0.5) * resolution, flat (i*ny + j)*nz + k."""
        ...

    def centres_in_box(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """(N, 3) centres of the Gaussians inside [lo, hi)."""
        ...


@dataclass(frozen=True)
class Grid2D:
    """A 2D occupancy grid in the map frame, laid out as nav_msgs/OccupancyGrid wants it.

    Attributes:
        data: (ny, nx) int8, row-major with row = y: ``data[j, i]`` is the cell whose lower-left corner is
            ``origin + (i, j) * resolution``; values :data:`GRID_OCCUPIED`, :data:`GRID_FREE`, :data:`GRID_UNKNOWN`.
        origin: (x, y) of the lower-left corner of cell (0, 0), metres.
        resolution: Cell size (m).
        z: Height (m) of the grid: the bottom of the projected band.
    """

    data: np.ndarray
    origin: tuple[float, float]
    resolution: float
    z: float

    @property
    def width(self) -> int:
        """Cells along x."""
        return int(self.data.shape[1])

    @property
    def height(self) -> int:
        """Cells along y."""
        return int(self.data.shape[0])

    def cell_of(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) int64 of (N, 2) map-frame points; points outside the grid get indices outside its shape."""
        p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        col = np.floor((p[:, 0] - self.origin[0]) / self.resolution).astype(np.int64)
        row = np.floor((p[:, 1] - self.origin[1]) / self.resolution).astype(np.int64)
        return row, col

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """(X, Y) (ny, nx) float64 map-frame centres of the cells."""
        x = self.origin[0] + (np.arange(self.width) + 0.5) * self.resolution
        y = self.origin[1] + (np.arange(self.height) + 0.5) * self.resolution
        return np.meshgrid(x, y, indexing="xy")


def _gaussian_columns(mapper: BandMap, bmin: np.ndarray, shape: tuple[int, int, int], res: float) -> np.ndarray:
    """(nx, ny) bool: the columns within half a cell (in x and y) of an OCCUPIED Gaussian centre in the band."""
    out = np.zeros(shape[:2], dtype=bool)
    mu = mapper.centres_in_box(bmin, bmin + np.asarray(shape) * res)
    if not len(mu):
        return out
    xy = mu[mapper.query(mu).state == STATE_OCCUPIED][:, :2] - bmin[:2]
    # Half a cell either way: a surface whose Gaussians sit just across a column boundary (their support
    # reaches over it) still blocks the column; obstacles grow by at most half a cell.
    for dx in (-0.5 * res, 0.5 * res):
        for dy in (-0.5 * res, 0.5 * res):
            ij = np.floor((xy + np.array([dx, dy])) / res).astype(np.int64)
            ok = np.all((ij >= 0) & (ij < shape[:2]), axis=1)
            out[ij[ok, 0], ij[ok, 1]] = True
    return out


def project_band(
    mapper: BandMap,
    *,
    lo_xy: tuple[float, float] | np.ndarray,
    hi_xy: tuple[float, float] | np.ndarray,
    min_z: float,
    max_z: float,
    resolution: float,
) -> Grid2D:
    """Project the map's band ``[min_z, max_z]`` over ``[lo_xy, hi_xy]`` onto a grid (rule in the module doc).

    Args:
        mapper: The map (held still meanwhile: a Mapper under the pipeline's map lock).
        lo_xy: (x, y) lower-left corner of the grid (m, map frame): the origin of cell (0, 0).
        hi_xy: (x, y) upper-right corner; the grid has ``ceil((hi - lo) / resolution)`` cells per axis.
        min_z: Bottom of the band (m).
        max_z: Top of the band (m); the band's top cells may reach above it by less than one cell.
        resolution: Cell size (m) of the grid and of the band's sampling.

    Raises:
        InputError: an empty or inverted box, a non-positive resolution, or a box too large to query.
    """
    lo = np.asarray(lo_xy, dtype=np.float64).reshape(2)
    hi = np.asarray(hi_xy, dtype=np.float64).reshape(2)
    if not max_z > min_z:
        raise InputError(f"max_z {max_z} must be above min_z {min_z}")
    res = float(resolution)
    bmin = np.array([lo[0], lo[1], min_z])
    shape, r = mapper.query_box(bmin, np.array([hi[0], hi[1], max_z]), res)
    state = r.state.reshape(shape)  # (nx, ny, nz): flat index (i*ny + j)*nz + k
    occupied = (state == STATE_OCCUPIED).any(axis=2)
    occupied |= _gaussian_columns(mapper, bmin, shape, res)
    # The box query's own reduction of a coarse cell: FREE when at least half its cells are.
    free = ~occupied & (2 * (state == STATE_FREE).sum(axis=2) >= shape[2])
    cols = np.full(occupied.shape, GRID_UNKNOWN, dtype=np.int8)
    cols[free] = GRID_FREE
    cols[occupied] = GRID_OCCUPIED
    return Grid2D(
        data=np.ascontiguousarray(cols.T),  # (ny, nx): row = y
        origin=(float(lo[0]), float(lo[1])),
        resolution=res,
        z=float(min_z),
    )
