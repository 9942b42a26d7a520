"""gem_occ_ros.occupancy_grid (the projection) and the pipeline's grid: a real Mapper fed the analytic box room, and
hand-made maps (the live node's grid: test/ros/test_occupancy_grid.py).

The room is [0, 5] x [0, 4] x [0, 2.6] with a furniture block [3.4, 4.4] x [0.6, 1.6] x [0, 0.8]; the camera
circles (1.9, 2.0) at 1.3 m looking outwards and down, so the floor right around its path is never seen.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest
from grid_regions import regions, wall_rows_blocked

from gem_occ_ros.config import MapperConfig
from gem_occ_ros.data.box_room import BoxRoom
from gem_occ_ros.errors import InputError
from gem_occ_ros.labels import STATE_FREE, STATE_OCCUPIED, STATE_UNKNOWN
from gem_occ_ros.mapper import Mapper
from gem_occ_ros.occupancy_grid import GRID_FREE, GRID_OCCUPIED, GRID_UNKNOWN, project_band
from gem_occ_ros.pipeline.map_access import MapAccess
from gem_occ_ros.tf_buffer import TransformBuffer
from gem_occ_ros.types import QueryResult

ROOM = BoxRoom(width=160, height=120)
N = 16
RES = 0.05
AROUND = {"lo_xy": (-0.5, -0.5), "hi_xy": (5.5, 4.5), "resolution": RES}
"""The room with a 0.5 m margin."""


@pytest.fixture(scope="module")
def mapper() -> Mapper:
    m = Mapper(MapperConfig())
    for i in range(N):
        m.integrate(ROOM.observation(i, N))
    return m


def test_walls_and_the_block_in_the_band_are_obstacles_and_the_seen_floor_is_free(mapper):
    g = project_band(mapper, min_z=0.1, max_z=1.2, **AROUND)
    assert g.data.dtype == np.int8 and g.data.shape == (100, 120) and (g.width, g.height) == (120, 100)
    assert g.origin == (-0.5, -0.5) and g.resolution == RES and g.z == 0.1
    assert set(np.unique(g.data)) <= {GRID_UNKNOWN, GRID_FREE, GRID_OCCUPIED}
    r = regions(g)
    assert wall_rows_blocked(g) == 1.0
    assert (g.data[r["block"]] == GRID_OCCUPIED).all()
    # Free only where the room is open: never on a wall, the block or outside.
    assert not (g.data[~r["inside"] | r["block"]] == GRID_FREE).any()
    assert not (g.data[r["open"]] == GRID_OCCUPIED).any()
    assert (g.data[r["open"]] == GRID_FREE).mean() > 0.35
    # Outside the room nothing is seen; under the camera's own path the floor never is.
    assert (g.data[r["outside"]] == GRID_UNKNOWN).all()
    row, col = g.cell_of(np.array([[1.9, 2.0]]))
    assert g.data[row[0], col[0]] == GRID_UNKNOWN


def test_a_band_above_the_block_leaves_it_free_and_the_walls_blocked(mapper):
    g = project_band(mapper, min_z=0.9, max_z=1.3, **AROUND)
    r = regions(g)
    assert not (g.data[r["block"]] == GRID_OCCUPIED).any()
    assert (g.data[r["block"]] == GRID_FREE).mean() > 0.3
    assert wall_rows_blocked(g) == 1.0
    # The floor (z = 0) and the block's top (0.8) lie below the band: nothing in the room is an obstacle.
    X, Y = g.centres()
    assert not (g.data[(X > 0.1) & (X < 4.9) & (Y > 0.1) & (Y < 3.9)] == GRID_OCCUPIED).any()


def test_a_band_over_the_whole_height_sees_the_walls_and_frees_only_open_columns(mapper):
    low = project_band(mapper, min_z=0.1, max_z=1.2, **AROUND)
    tall = project_band(mapper, min_z=0.1, max_z=1.8, **AROUND)  # above the camera's view at 1.3 m
    r = regions(low)
    assert wall_rows_blocked(tall) == 1.0 and (tall.data[r["block"]] == GRID_OCCUPIED).all()
    # Free columns of the taller band are only open ones: none outside the room, none over the block.
    assert (tall.data == GRID_FREE).sum() > 0
    assert not (tall.data[~r["inside"] | r["block"]] == GRID_FREE).any()


class HandMadeMap:
    """A map answering the band queries from a given (nx, ny, nz) state array and Gaussian centres."""

    def __init__(self, state: np.ndarray, centres: np.ndarray, centre_state: int = STATE_OCCUPIED) -> None:
        self.state, self.centres, self.centre_state = state, centres, centre_state
        self.boxes: list[tuple[np.ndarray, np.ndarray, float]] = []

    @staticmethod
    def _result(state: np.ndarray) -> QueryResult:
        n = state.size
        return QueryResult(
            state=state.ravel().astype(np.uint8),
            label=np.zeros(n, np.uint8),
            p_occ=np.zeros(n, np.float32),
            label_prob=np.zeros(n, np.float32),
        )

    def query_box(self, bbox_min, bbox_max, resolution):
        self.boxes.append((np.asarray(bbox_min), np.asarray(bbox_max), resolution))
        nx, ny, nz = self.state.shape
        return (nx, ny, nz), self._result(self.state)

    def query(self, points):
        return self._result(np.full(len(points), self.centre_state, np.uint8))

    def centres_in_box(self, lo, hi):
        c = self.centres
        return c[np.all((c >= lo) & (c < hi), axis=1)]


def test_the_column_rule_and_the_row_major_layout_on_a_hand_made_map():
    nx, ny, nz = 4, 3, 4
    state = np.full((nx, ny, nz), STATE_UNKNOWN, np.uint8)
    state[0, 0] = STATE_FREE  # all free
    state[1, 0, :2] = STATE_FREE  # exactly half free: free
    state[2, 0, :1] = STATE_FREE  # a quarter: unknown
    state[3, 0] = STATE_FREE
    state[3, 0, 3] = STATE_OCCUPIED  # one occupied cell outweighs three free ones
    state[0, 2] = STATE_FREE  # free cells, but a Gaussian centre in the column (below)
    # Gaussians mark the columns within half a cell: one in column (0, 1) near (0, 2) marks both; one near the
    # corner of columns (1..2, 1..2) marks all four; one above the band is ignored.
    centres = np.array([[10.01, 20.11, 0.2], [10.099, 20.099, 0.2], [10.17, 20.07, 2.0]])
    m = HandMadeMap(state, centres)
    g = project_band(m, lo_xy=(10.0, 20.0), hi_xy=(10.2, 20.15), min_z=0.1, max_z=0.3, resolution=0.05)
    lo, hi, res = m.boxes[0]
    np.testing.assert_allclose(lo, [10.0, 20.0, 0.1])
    np.testing.assert_allclose(hi, [10.2, 20.15, 0.3])
    assert res == 0.05
    U, F, O = GRID_UNKNOWN, GRID_FREE, GRID_OCCUPIED
    expected = np.array(
        [
            [F, F, U, O],  # row j = 0 (y = 20.0 .. 20.05), columns i = 0..3
            [O, O, O, U],
            [O, O, O, U],
        ],
        np.int8,
    )
    np.testing.assert_array_equal(g.data, expected)
    row, col = g.cell_of(np.array([[10.16, 20.01], [10.01, 20.14]]))
    assert list(zip(row.tolist(), col.tolist(), strict=True)) == [(0, 3), (2, 0)]
    # A Gaussian that is not OCCUPIED at its centre (contradicted by free space) blocks nothing.
    g2 = project_band(
        HandMadeMap(state, centres, STATE_FREE), lo_xy=(10.0, 20.0), hi_xy=(10.2, 20.15), min_z=0.1, max_z=0.3,
        resolution=0.05,
    )  # fmt: skip
    assert g2.data[2, 0] == F and g2.data[1, 1] == U


def test_an_inverted_band_is_refused(mapper):
    with pytest.raises(InputError, match="max_z"):
        project_band(mapper, min_z=1.0, max_z=1.0, **AROUND)
    with pytest.raises(InputError):
        project_band(mapper, lo_xy=(1.0, 1.0), hi_xy=(0.0, 2.0), min_z=0.1, max_z=1.0, resolution=RES)


def access(mapper: Mapper, **node: object) -> MapAccess:
    cfg = MapperConfig()
    for k, v in node.items():
        setattr(cfg.node, k, v)
    return MapAccess(cfg, mapper=mapper, tf=TransformBuffer(), tf_lock=threading.RLock())


def test_grid_scopes_local_map_off_and_the_cell_budget(mapper):
    T = ROOM.pose(0, N)
    cam = T[:2, 3]
    local = access(mapper, grid_scope="local", local_radius=1.0, grid_min_z=0.1, grid_max_z=1.2)
    lo, hi = local.grid_box(T)
    # A square of local_radius around the camera, snapped outwards to the grid's lattice.
    assert np.all(lo[:2] <= cam - 1.0) and np.all(lo[:2] > cam - 1.0 - RES)
    assert np.all(hi[:2] >= cam + 1.0) and np.all(hi[:2] < cam + 1.0 + RES)
    np.testing.assert_allclose(lo[:2] / RES, np.round(lo[:2] / RES), atol=1e-9)
    assert (lo[2], hi[2]) == (0.1, 1.2)
    g = local.occupancy_grid(T)
    assert g is not None and g.z == 0.1
    np.testing.assert_allclose(g.origin, lo[:2])
    full = project_band(mapper, lo_xy=lo[:2], hi_xy=hi[:2], min_z=0.1, max_z=1.2, resolution=RES)
    np.testing.assert_array_equal(g.data, full.data)
    assert local.occupancy_grid(None) is None  # local scope before any camera

    whole = access(mapper, grid_scope="map")
    b = mapper.bounds()
    assert b is not None
    lo, hi = whole.grid_box(None)
    assert np.all(lo[:2] <= b[0][:2] - RES + 1e-9) and np.all(hi[:2] >= b[1][:2] + RES - 1e-9)
    g = whole.occupancy_grid(None)
    assert g is not None and g.data.shape[1] >= (b[1][0] - b[0][0]) / RES
    assert (g.data == GRID_OCCUPIED).any() and (g.data == GRID_FREE).any()

    assert access(mapper, grid_scope="off").occupancy_grid(T) is None

    # Over the budget of band cells, x and y shrink around the camera (z keeps the band).
    small = access(mapper, grid_scope="map", max_publish_cells=20_000, grid_min_z=0.1, grid_max_z=1.2)
    lo, hi = small.grid_box(T)
    assert (lo[2], hi[2]) == (0.1, 1.2)
    assert 20_000 * 0.8 <= small.box_cells(lo, hi, RES) <= 20_000 * 1.25  # the lattice adds a cell at most
    assert np.all(lo[:2] <= cam) and np.all(hi[:2] >= cam)
    g = small.occupancy_grid(T)
    assert g is not None and g.data.size * 22 == small.box_cells(lo, hi, RES)  # 22 band cells per column


def test_pipeline_grid_follows_the_newest_camera():
    from gem_occ_ros.pipeline import MappingPipeline
    from gem_occ_ros.ros.feed import frame_messages
    from gem_occ_ros.sync import PUBLISH_ORDER

    cfg = MapperConfig()
    cfg.node.local_radius = 1.5
    p = MappingPipeline(cfg, realtime=False)
    assert p.occupancy_grid() is None
    for i in range(4):
        msgs = frame_messages(ROOM.observation(i, 4))
        for stream in PUBLISH_ORDER:
            if stream in msgs:
                p.on_stream("camera", stream, msgs[stream])
    p.drain()
    g = p.occupancy_grid()
    assert g is not None
    pose = p.last_pose
    assert pose is not None
    row, col = g.cell_of(pose[None, :2, 3])
    assert abs(row[0] - g.height / 2) <= 1 and abs(col[0] - g.width / 2) <= 1
    assert (g.data == GRID_OCCUPIED).any()
