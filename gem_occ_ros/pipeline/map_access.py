"""The map behind the pipeline's lock: integrating, queries as the node's services ask them, the published
cloud's box, the occupancy grid, the building graph, and save / load / reset.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gem_occ_ros.config import MapperConfig
from gem_occ_ros.errors import InputError
from gem_occ_ros.hierarchy.graph import GraphEdge, SubmapNode
from gem_occ_ros.labels import STATE_OCCUPIED
from gem_occ_ros.occupancy_grid import Grid2D, project_band
from gem_occ_ros.tf_buffer import TransformBuffer, TransformError
from gem_occ_ros.types import Observation, ObservationGroup, QueryResult

if TYPE_CHECKING:
    from gem_occ_ros.core.steps import IntegrateStats
    from gem_occ_ros.mapper import Mapper

__all__ = ["Box", "MapAccess", "ReadCounts", "SubmapGraph"]

_log = logging.getLogger("gem_occ_ros.pipeline")

Box = tuple[np.ndarray, np.ndarray]
"""(min, max) corners (3,) float64 of an axis-aligned box in the map frame."""
SubmapGraph = tuple[list[SubmapNode], list[GraphEdge], int]
"""(submaps, edges, active submap id) as the node publishes them."""


def _cell_keys(ijk: np.ndarray) -> np.ndarray:
    """(N,) int64 keys of the (N, 3) non-negative cell indices ``ijk``, equal exactly for equal rows.

    One packed int64 per row where the indices fit (sorting them is 10x faster than ``np.unique`` over rows,
    which sorts void records: 92 ms against 8 ms for 48k rows), else the row's rank among the distinct rows.
    """
    # Imported here: the core pulls in numba, which ingest and synchronization alone never need.
    from gem_occ_ros.core.spatial_hash import pack_keys

    if ijk.shape[0] == 0 or int(ijk.max()) < 1 << 20:
        return pack_keys(ijk)
    return np.unique(ijk.reshape(-1, 3), axis=0, return_inverse=True)[1].reshape(-1).astype(np.int64)


def _no_voxels() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return np.zeros((0, 3), np.float32), np.zeros(0, np.uint8), np.zeros(0, np.float32)


def _crop(lo: np.ndarray, hi: np.ndarray, centre: np.ndarray | None, ratio: float) -> Box:
    """The box [lo, hi] (any number of axes) shrunk around ``centre`` (or its own centre) so that its cells
    scale by ``ratio`` < 1, keeping the aspect ratio; a centre outside the box keeps the shrunk size there."""
    c = centre if centre is not None else 0.5 * (lo + hi)
    half = 0.5 * (hi - lo) * ratio ** (1.0 / lo.size)
    lo, hi = np.maximum(lo, c - half), np.minimum(hi, c + half)
    if np.any(hi <= lo):
        lo, hi = c - half, c + half
    return lo, hi


@dataclass(frozen=True)
class ReadCounts:
    """How the map's readers were served since the MapAccess was made.

    Attributes:
        from_view: Reads answered by the read view of the last complete frame (no wait for the frame in flight).
        from_map: Reads answered by the map itself, under its lock.
        wait_ms_max: The longest a read of the map itself waited for the lock (ms).
        views: Read views taken.
    """

    from_view: int
    from_map: int
    wait_ms_max: float
    views: int


class MapAccess:
    """The Mapper and :attr:`lock`, held while the map changes or is read: queries never see a half-integrated
    frame.

    Readers (queries, the published outputs) answer from a *read view* when there is a current one: a copy of
    the map taken under the lock at the end of a frame (``Mapper.read_view``), current until the next frame
    completes. A read during the frame in flight therefore answers the map after the last complete frame at
    once, never a half-integrated one and without waiting. Views are taken only while someone queries: at the
    end of each frame that completes within ``node.read_view_hold`` seconds of a point or box query (the cost,
    ``read_view`` in the frame's stages, grows with the map: 3 ms at 26k Gaussians, 12 ms at 186k). The
    published outputs use a current view but do not ask for one. Without a current view a read takes the lock
    and waits for the frame in flight.

    Args:
        config: The whole configuration (map_frame, pose_source and the ``node`` section are used here).
        mapper: The map.
        tf: The TF buffer that points in other frames are transformed with, read under ``tf_lock``.
        tf_lock: The lock of the TF buffer (the pipeline's input lock).
        clock: Monotonic seconds (the ``node.read_view_hold`` window).
    """

    def __init__(
        self,
        config: MapperConfig,
        *,
        mapper: Mapper,
        tf: TransformBuffer,
        tf_lock: threading.RLock,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.config = config
        self.lock = threading.RLock()
        self._mapper = mapper
        self._tf, self._tf_lock = tf, tf_lock
        self._version = 0
        self._clock = clock
        self._view: tuple[int, Mapper] | None = None  # (version it copies, the copy); replaced whole, never mutated
        self._read_at = -math.inf  # monotonic time of the last read that asked for views
        self._count_lock = threading.Lock()  # the read counters: readers run on several threads
        self._reads_view = self._reads_map = self._views = 0
        self._wait_max = 0.0

    # ------------------------------------------------------------------ the map itself
    @property
    def mapper(self) -> Mapper:
        """The current Mapper (replaced by :meth:`load`); hold :attr:`lock` while using it."""
        return self._mapper

    @contextlib.contextmanager
    def locked(self) -> Iterator[Mapper]:
        """``with access.locked() as m:`` — the Mapper, with no integrate running meanwhile."""
        with self.lock:
            yield self._mapper

    @property
    def version(self) -> int:
        """Increments whenever the map changes."""
        return self._version

    @contextlib.contextmanager
    def reading(self, *, want_view: bool = False) -> Iterator[Mapper]:
        """``with access.reading() as m:`` — the map after the last complete frame, to read only.

        The current read view when there is one (no wait), else the Mapper under :attr:`lock` (waiting for the
        frame in flight).

        Args:
            want_view: Count this read as one that asks the next frames for views (``node.read_view_hold``):
                the queries of the node's service.
        """
        if want_view:
            self._read_at = self._clock()
        view = self._view
        if view is not None and view[0] == self._version:
            with self._count_lock:
                self._reads_view += 1
            yield view[1]
            return
        t0 = time.perf_counter()
        with self.lock:
            with self._count_lock:
                self._wait_max = max(self._wait_max, 1e3 * (time.perf_counter() - t0))
                self._reads_map += 1
            yield self._mapper

    def read_counts(self) -> ReadCounts:
        """How the readers were served so far."""
        with self._count_lock:
            return ReadCounts(
                from_view=self._reads_view, from_map=self._reads_map, wait_ms_max=self._wait_max, views=self._views
            )

    def _update_view(self, stats: IntegrateStats) -> None:
        """Under the lock, after a frame: a new read view when a query came within ``node.read_view_hold`` s."""
        hold = self.config.node.read_view_hold
        self._view = None  # readers use the map itself meanwhile; the memory of an old copy is given back
        if hold > 0 and self._clock() - self._read_at <= hold:
            t0 = time.perf_counter()
            try:
                view = self._mapper.read_view()
            except Exception:
                # The frame is in the map already: a copy that fails must not count it as failed. Readers wait for
                # the frames in flight instead, as with read_view_hold 0.
                _log.exception("copying the map for its readers failed; they read the map itself")
                return
            self._view = (self._version, view)
            with self._count_lock:
                self._views += 1
            stats.ms["read_view"] = 1e3 * (time.perf_counter() - t0)

    def integrate(self, item: Observation | ObservationGroup) -> IntegrateStats:
        """Integrate one frame (errors propagate; the map is unchanged on a bad observation).

        The predictor runs before the lock is taken (it reads nothing of the map), so readers without a current
        read view wait only for the fusion. Returns the memory's stats, whose ``ms`` also has ``predictor`` and
        ``wait_map`` (the time spent waiting for the lock).
        """
        t0 = time.perf_counter()
        evidences = self._mapper.predict(item)
        t1 = time.perf_counter()
        with self.lock:
            t2 = time.perf_counter()
            stats = self._mapper.integrate_evidence(evidences)
            self._version += 1
            self._update_view(stats)
        stats.ms["predictor"], stats.ms["wait_map"] = 1e3 * (t1 - t0), 1e3 * (t2 - t1)
        stats.ms["total"] = stats.ms.get("total", 0.0) + stats.ms["predictor"] + stats.ms.get("read_view", 0.0)
        return stats

    def size(self) -> tuple[int, float]:
        """(Gaussians, memory in MB) of the map."""
        with self.reading() as m:
            return m.num_gaussians, m.memory_bytes() / 1e6

    def save(self, path: str | Path) -> None:
        """Save the map (consistent: no integrate runs while writing)."""
        with self.lock:
            self._mapper.save(Path(path))

    def load(self, path: str | Path) -> None:
        """Replace the map by the one in ``path``, keeping the running predictor; on any error the map is kept."""
        from gem_occ_ros.mapper import load_map

        # Outside the lock: a bad file never touches the map. The predictor's weights are already loaded.
        new = load_map(Path(path), predictor=self._mapper.predictor)
        with self.lock:
            self._mapper = new
            self._version += 1
            self._view = None

    def reset(self) -> None:
        """Empty the map."""
        with self.lock:
            self._mapper.reset()
            self._version += 1
            self._view = None

    # ------------------------------------------------------------------ queries
    def transform_to_map(self, points: np.ndarray, frame_id: str, stamp_ns: int = 0) -> np.ndarray:
        """Points (N, 3) in ``frame_id`` at ``stamp_ns`` (0 = latest) to the map frame via the TF buffer.

        Raises:
            InputError: the frame is not the map frame and no transform is available.
        """
        frame_id = frame_id.lstrip("/")
        if frame_id in ("", self.config.map_frame):
            return points
        if self.config.pose_source not in ("tf", "odom"):
            raise InputError(
                f"frame {frame_id!r} is not the map frame {self.config.map_frame!r}, and with pose_source: "
                f"{self.config.pose_source} the node keeps no TF buffer; send points in the map frame"
            )
        with self._tf_lock:
            try:
                T = self._tf.lookup(self.config.map_frame, frame_id, stamp_ns or None)
            except TransformError as exc:
                raise InputError(f"cannot transform from {frame_id!r}: {exc}") from exc
        return points @ T[:3, :3].T + T[:3, 3]

    def query(
        self, points: np.ndarray, *, frame_id: str = "", stamp_ns: int = 0, want_view: bool = True
    ) -> QueryResult:
        """Occupancy at (N, 3) points given in ``frame_id`` (empty = map frame).

        Args:
            want_view: Ask the next frames for read views (see :meth:`reading`); False for the outputs' reads.
        """
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        pts = self.transform_to_map(pts, frame_id, stamp_ns)
        with self.reading(want_view=want_view) as m:
            return m.query(pts, threads=self.config.node.query_threads)

    def query_box(
        self, bbox_min: np.ndarray, bbox_max: np.ndarray, resolution: float, *, frame_id: str = "", stamp_ns: int = 0
    ) -> tuple[tuple[int, int, int], QueryResult]:
        """Dense box query; cell (i, j, k) has centre bbox_min + (i+0.5, j+0.5, k+0.5) * resolution.

        A box in another frame is axis-aligned in that frame; its cell centres are transformed and queried.
        """
        frame_id = frame_id.lstrip("/")
        if frame_id in ("", self.config.map_frame):
            with self.reading(want_view=True) as m:
                shape, res = m.query_box(
                    np.asarray(bbox_min, float),
                    np.asarray(bbox_max, float),
                    resolution,
                    threads=self.config.node.query_threads,
                )
            return (int(shape[0]), int(shape[1]), int(shape[2])), res
        # Imported here: the core pulls in numba, which ingest and synchronization alone never need.
        from gem_occ_ros.core.query import box_centres, box_shape

        shape = box_shape(bbox_min, bbox_max, resolution)
        centres = box_centres(np.asarray(bbox_min, float), shape, resolution)
        return shape, self.query(centres, frame_id=frame_id, stamp_ns=stamp_ns)

    @staticmethod
    def box_cells(bbox_min: np.ndarray, bbox_max: np.ndarray, resolution: float) -> int:
        """Cells a box query would have (for size limits before any allocation)."""
        if not (np.isfinite(resolution) and resolution > 0):
            raise InputError(f"resolution: must be positive, got {resolution}")
        ext = np.asarray(bbox_max, float) - np.asarray(bbox_min, float)
        if not np.all(np.isfinite(ext)) or np.any(ext <= 0):
            raise InputError(f"bbox_max {list(bbox_max)} must exceed bbox_min {list(bbox_min)} on every axis")
        with np.errstate(over="ignore"):
            per_axis = np.maximum(np.ceil(ext / resolution - 1e-6), 1)
        if not np.all(np.isfinite(per_axis)):
            raise InputError(
                f"box {list(bbox_min)} .. {list(bbox_max)} at {resolution:g} m has more cells than can be counted"
            )
        return math.prod(int(v) for v in per_axis)  # exact: a float product overflows for huge boxes

    # ------------------------------------------------------------------ outputs
    def bounds(self) -> Box | None:
        """(min, max) corners of the map, or None while it is empty."""
        with self.reading() as m:
            b = m.bounds()
        if b is None:
            return None
        lo, hi = (np.asarray(v, dtype=np.float64).reshape(3) for v in b)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))) or np.any(hi < lo):
            return None
        return lo, hi

    def publish_box(self, camera: np.ndarray | None) -> Box | None:
        """The box of ``node.publish_scope`` (cropped to ``node.max_publish_cells``), or None if nothing to show.

        Args:
            camera: T_map_cam of the newest frame (the centre of the ``local`` scope and of the crop), or None.
        """
        nc = self.config.node
        res = nc.publish_resolution
        centre = None if camera is None else camera[:3, 3]
        box = None
        if nc.publish_scope in ("map", "submap"):
            box = self._submap_box() if nc.publish_scope == "submap" else None
            box = box or self.bounds()
            if box is not None:
                box = (box[0] - res, box[1] + res)  # a margin so the boundary cells are whole
        if box is None and centre is not None:
            r = nc.local_radius
            box = (centre - r, centre + r)
        if box is None:
            return None
        lo, hi = box
        cells = self.box_cells(lo, hi, res) if np.all(hi > lo) else 0
        if cells == 0:
            return None
        if cells > nc.max_publish_cells:
            # Crop around the camera (or the box centre) to the cell budget, keeping the aspect ratio.
            lo, hi = _crop(lo, hi, centre, nc.max_publish_cells / cells)
        return lo, hi

    def grid_box(self, camera: np.ndarray | None) -> Box | None:
        """The 3D box of ``node.grid_scope`` (x, y of the grid, z of the band), or None (off, or nothing to show).

        x and y snap outwards to multiples of ``node.grid_resolution``, so successive grids share one lattice;
        beyond ``node.max_publish_cells`` band cells, x and y are cropped around the camera as the cloud's box is.

        Args:
            camera: T_map_cam of the newest frame (the centre of the ``local`` scope and of the crop), or None.
        """
        nc = self.config.node
        if nc.grid_scope == "off":
            return None
        res = nc.grid_resolution
        centre = None if camera is None else camera[:2, 3]
        box = None
        if nc.grid_scope == "map":
            b = self.bounds()
            if b is not None:
                box = (b[0][:2] - res, b[1][:2] + res)  # a margin so the boundary cells are whole
        if box is None and centre is not None:
            r = nc.local_radius
            box = (centre - r, centre + r)
        if box is None:
            return None

        def band(lo: np.ndarray, hi: np.ndarray) -> Box:
            lo, hi = np.floor(lo / res) * res, np.ceil(hi / res) * res
            return np.array([lo[0], lo[1], nc.grid_min_z]), np.array([hi[0], hi[1], nc.grid_max_z])

        lo3, hi3 = band(*box)
        cells = self.box_cells(lo3, hi3, res)
        if cells > nc.max_publish_cells:
            lo3, hi3 = band(*_crop(lo3[:2], hi3[:2], centre, nc.max_publish_cells / cells))
        return lo3, hi3

    def occupancy_grid(self, camera: np.ndarray | None) -> Grid2D | None:
        """The grid of ``node.grid_scope``: the band ``node.grid_min_z`` .. ``grid_max_z`` projected (see
        :mod:`gem_occ_ros.occupancy_grid`), or None (off, or nothing to show).

        Args:
            camera: As for :meth:`grid_box`.
        """
        box = self.grid_box(camera)
        if box is None:
            return None
        lo, hi = box
        nc = self.config.node
        with self.reading() as m:
            return project_band(
                m,
                lo_xy=lo[:2],
                hi_xy=hi[:2],
                min_z=nc.grid_min_z,
                max_z=nc.grid_max_z,
                resolution=nc.grid_resolution,
            )

    def _submap_box(self) -> Box | None:
        submaps, _, active = self.submap_graph()
        for s in sorted(submaps, key=lambda s: s.id != active):  # the camera's submap first
            if s.id == active or s.active:
                return np.asarray(s.bounds_min, float), np.asarray(s.bounds_max, float)
        return None

    def occupied_voxels(self, camera: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Occupied cells of the publish scope: centres (N, 3) float32, labels (N,) uint8, p_occ (N,) float32.

        Args:
            camera: As for :meth:`publish_box`.
        """
        box = self.publish_box(camera)
        if box is None:
            return _no_voxels()
        lo, hi = box
        res = self.config.node.publish_resolution
        with self.reading() as m:
            mu = m.centres_in_box(lo, hi)
        if not len(mu):
            return _no_voxels()
        # A cell is published when it holds the centre of a Gaussian that is OCCUPIED at its own centre: the
        # surface's own cells. The occupied band is about a centimetre thick along a surface's normal, so a
        # surface on a cell face is OCCUPIED at neither neighbouring cell centre; its Gaussians' centres still
        # lie in the cells it passes through. Each cell shows the label and P_occ of its most probable centre.
        r = self.query(mu, want_view=False)
        occ = np.flatnonzero(r.state == STATE_OCCUPIED)
        if not len(occ):
            return _no_voxels()
        ijk = np.floor((mu[occ] - lo) / res).astype(np.int64)
        p_occ = r.p_occ[occ]
        keys = _cell_keys(ijk)
        order = np.lexsort((-p_occ, keys))  # by cell, the most probable centre first
        first = order[np.r_[True, keys[order[1:]] != keys[order[:-1]]]]
        centres = lo + (ijk[first] + 0.5) * res
        return centres.astype(np.float32), r.label[occ][first].astype(np.uint8), p_occ[first].astype(np.float32)

    def submap_graph(self, stamp_ns: int = 0) -> SubmapGraph:
        """The building graph; without room submaps, one submap spanning the map (updated at ``stamp_ns``)."""
        with self.reading() as m:
            graph = m.submap_graph()
            n = m.num_gaussians
        if graph is not None and graph.nodes:
            return list(graph.nodes), list(graph.edges), int(graph.active_submap)
        b = self.bounds()
        lo, hi = b if b is not None else (np.zeros(3), np.zeros(3))
        anchor = np.eye(4)
        anchor[:3, 3] = 0.5 * (lo + hi)
        single = SubmapNode(
            id=0,
            bounds_min=(float(lo[0]), float(lo[1]), float(lo[2])),
            bounds_max=(float(hi[0]), float(hi[1]), float(hi[2])),
            num_gaussians=n,
            anchor=anchor,
            last_update_ns=stamp_ns,
            active=True,
        )
        return [single], [], 0
