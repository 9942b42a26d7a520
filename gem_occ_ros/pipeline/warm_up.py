"""The kernel warm-up: a throw-away Mapper driven through every kernel on a tiny two-room box scene.

The first integrate of a process compiles (or loads from numba's disk cache) the kernels and builds the
predictor; doing it before the first real frame keeps the first frames from being dropped while the worker is
stuck. Beyond the first frame, kernels of the hierarchical memory run only once the map has rooms:
maintenance (merge, compaction), a room leaving the local cache (compact submap, filed free space), queries
over such a room (splat and raster of its compact arrays, decoded point queries), a glimpse into it through a
door and its return to the cache, saving the map and loading it back. The warm-up drives its mapper through
all of these with a configuration that makes them happen within a few frames (segmentation every 3 frames,
a room leaves the cache 1 frame after its last evidence). Only the configuration's periods differ from the
real map's: array types, hence the compiled kernels, are the same.
"""

from __future__ import annotations

import copy
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gem_occ_ros.config import MapperConfig
from gem_occ_ros.data.box_room import Scene, pinhole_directions
from gem_occ_ros.labels import FLOOR, TABLE
from gem_occ_ros.types import Observation, ObservationGroup

if TYPE_CHECKING:
    from gem_occ_ros.mapper import Mapper

__all__ = ["run_warm_up", "warm_up_config", "warm_up_steps"]

_ROOMS = (
    Scene(np.array([0.0, 0.0, 0.0]), np.array([4.0, 4.0, 2.5])),
    Scene(np.array([4.0, 0.0, 0.0]), np.array([8.0, 4.0, 2.5])),
)
"""Two rooms sharing the wall x = 4 m, with a door in it (below)."""
_DOOR_X = 4.0
_DOOR = (np.array([1.7, 0.0]), np.array([2.3, 2.1]))  # (y, z) ranges of the door in the shared wall
_BOX = (np.array([-0.2, -0.2, -0.2]), np.array([8.2, 4.2, 2.7]))
_SMALL_BOX = (np.array([1.0, 1.9, 1.0]), np.array([1.2, 2.1, 1.2]))
_QUERY_POINTS = np.array(
    [[x, 2.0, z] for x in (0.0, 1.0, 2.0, 3.0, 5.0, 6.0, 7.0, 8.0) for z in (0.0, 1.2)]
)  # on the floor and the end walls, and along the camera rows: occupied and free answers in both rooms
# Viewpoints (room index, camera position): room A, then room B long enough for A to leave the cache, the
# queries, a look through the door from B (a glimpse of A), and back to A (A is paged in again).
_PATH = (
    (0, (2.0, 2.0, 1.2)), (0, (1.5, 2.5, 1.3)), (1, (6.0, 2.0, 1.2)), (1, (6.5, 1.5, 1.2)), (1, (5.5, 2.5, 1.3)),
    "query", (1, (6.0, 2.0, 1.0)), (1, (5.0, 2.0, 1.2)), (0, (2.0, 2.0, 1.2)), (0, (2.5, 1.5, 1.2)), "query",
)  # fmt: skip
# Cube faces (forward, down) in the world (z up); the optical frame is x right, y down, z forward.
_FACES = (
    ((1, 0, 0), (0, 0, -1)), ((0, -1, 0), (0, 0, -1)), ((-1, 0, 0), (0, 0, -1)), ((0, 1, 0), (0, 0, -1)),
    ((0, 0, 1), (1, 0, 0)), ((0, 0, -1), (-1, 0, 0)),
)  # fmt: skip
_SIZE = 32  # face side (px)


def run_warm_up(mapper: Mapper, config: MapperConfig) -> None:
    """Run every kernel once in a throw-away Mapper of ``config`` sharing ``mapper``'s predictor.

    Raises:
        Exception: whatever the throw-away mapper raises (``mapper`` itself is never touched).
    """
    # Imported here: the core pulls in numba, which ingest and synchronization alone never need.
    from gem_occ_ros.mapper import Mapper, load_map

    scratch = Mapper(warm_up_config(config), predictor=mapper.predictor)
    for step in warm_up_steps():
        if isinstance(step, str):  # queries over both rooms (one of them inactive by then)
            scratch.query(_QUERY_POINTS)
            scratch.query_box(_BOX[0], _BOX[1], 0.1)
            # A box small against the free-space table probes it voxel by voxel (core.free_raster).
            scratch.query_box(_SMALL_BOX[0], _SMALL_BOX[1], 0.05)
        else:
            scratch.integrate(step)
    scratch.maintain()
    scratch.query(np.zeros((0, 3)))
    # A map read from a file rebuilds its tables (the free-space table's inserts, the hash lists), as the
    # node's load_map service does: the first load must not wait for numba either.
    with tempfile.TemporaryDirectory(prefix="gem_occ_warm_up_") as tmp:
        path = Path(tmp) / "warm_up.gemocc"
        scratch.save(path)
        load_map(path, predictor=mapper.predictor).query_box(_BOX[0], _BOX[1], 0.1)


def warm_up_config(config: MapperConfig) -> MapperConfig:
    """``config`` with periods that take a throw-away map through every hierarchy step within a few frames."""
    cfg = copy.deepcopy(config)
    cfg.mapper.maintenance_period = 1
    h = cfg.hierarchy
    h.segment_period, h.deactivate_after, h.deactivate_per_frame = 3, 1, 0
    h.min_room_area, h.activate_fraction, h.memory_budget_mb = 0.5, 0.5, 0.0
    h.compact_on_deactivate = True
    return cfg


def _view(room: int, cam: np.ndarray, stamp: float) -> ObservationGroup:
    """Six cube faces seen from ``cam`` in room ``room`` of the two-room scene (depth traced exactly)."""
    n = _SIZE
    f = n / 2.0
    K = np.array([[f, 0.0, (n - 1) / 2.0], [0.0, f, (n - 1) / 2.0], [0.0, 0.0, 1.0]])
    rays = pinhole_directions(K, n, n).reshape(-1, 3)
    obs = []
    for i, (fwd, down) in enumerate(_FACES):
        z, y = np.array(fwd, float), np.array(down, float)
        R = np.stack([np.cross(y, z), y, z], axis=1)
        d = rays @ R.T  # z = 1 in the camera: the ray parameter is the depth
        t, sem, axis = _ROOMS[room].cast(cam, d)
        hit = cam + t[:, None] * d
        door = (axis == 0) & np.all((hit[:, 1:] >= _DOOR[0]) & (hit[:, 1:] <= _DOOR[1]), axis=1)
        door &= np.isclose(hit[:, 0], _DOOR_X)
        if door.any():  # through the door: on to the far wall of the other room
            t[door], sem[door], _ = _ROOMS[1 - room].cast(cam, d[door])
            hit[door] = cam + t[door, None] * d[door]
        sem[(sem == FLOOR) & (np.abs(hit[:, 0] - 2.0 - 4.0 * room) < 0.4)] = TABLE  # a mark painted on the floor
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, cam
        rgb = np.empty((n, n, 3), np.uint8)
        rgb[...] = ((40 * sem.reshape(n, n, 1).astype(np.int64) + 20 * i) % 256).astype(np.uint8)
        obs.append(
            Observation(
                stamp=stamp,
                rgb=rgb,
                K=K,
                T_world_cam=T,
                depth=t.reshape(n, n).astype(np.float32),
                semantic=sem.reshape(n, n),
                camera=f"warm_up_{i}",
            )
        )
    return ObservationGroup(obs)


def warm_up_steps() -> Iterator[ObservationGroup | Observation | str]:
    """The warm-up sequence: groups along ``_PATH``, ``"query"`` marks, then one single-camera frame."""
    k = 0
    for item in _PATH:
        if isinstance(item, str):
            yield item
            continue
        room, cam = item
        k += 1
        yield _view(room, np.asarray(cam, float), 0.1 * k)
    last = _view(0, np.array([2.0, 2.0, 1.2]), 0.1 * (k + 1))
    yield last.observations[0]  # a plain Observation (one camera) takes the same kernels through its own path
