"""The one data path from ROS messages to the map, shared by ``gem_occ_node`` and ``gem-occ replay``.

No rclpy here: messages are duck-typed (rclpy objects or rosbags-deserialized ones) and converted with
``msg_adapters``. The node calls the ``on_*`` methods from its subscription callbacks (they only
synchronize and enqueue) and :meth:`MappingPipeline.process_next` from a worker thread; the offline
replay calls the same ``on_*`` methods and then :meth:`MappingPipeline.drain`, so replay runs exactly
the node's synchronization, conversion and integration code.

Offline (``realtime=False``) the queue applies back-pressure (the oldest frame is integrated inline
when the queue is full) instead of dropping, and timeouts run in message time only: replaying one
bag twice gives the same map.

The parts: :mod:`.ingest` (synchronization and conversion), :mod:`.worker` (the queue and integration),
:mod:`.map_access` (the map behind its lock: queries, published cloud, occupancy grid, graph,
save / load / reset), :mod:`.stats` (counters), :mod:`.warm_up` (compiling the kernels before the first frame).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Mapping
from contextlib import AbstractContextManager
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gem_occ_ros.config import MapperConfig
from gem_occ_ros.pipeline.ingest import Ingest, RosMessage
from gem_occ_ros.pipeline.map_access import Box, MapAccess, SubmapGraph
from gem_occ_ros.pipeline.stats import Counters, PipelineStats, RateLimitedLog
from gem_occ_ros.pipeline.warm_up import run_warm_up
from gem_occ_ros.pipeline.worker import FrameQueue
from gem_occ_ros.sync import StampSynchronizer
from gem_occ_ros.tf_buffer import TransformBuffer
from gem_occ_ros.types import QueryResult

if TYPE_CHECKING:
    from gem_occ_ros.hierarchy.graph import SubmapNode
    from gem_occ_ros.mapper import Mapper
    from gem_occ_ros.occupancy_grid import Grid2D

__all__ = ["MappingPipeline", "PipelineStats", "RateLimitedLog"]

_log = logging.getLogger("gem_occ_ros.pipeline")


def _make_mapper(config: MapperConfig) -> Mapper:
    # Imported here: the core pulls in numba, which ingest and synchronization alone never need.
    from gem_occ_ros.mapper import Mapper

    return Mapper(config)


class MappingPipeline:
    """Synchronizes camera streams, queues observations and integrates them into a Mapper.

    Args:
        config: The whole configuration (cameras, pose_source, map_frame and the ``node`` section are used
            here; the mapper gets the rest).
        mapper: An existing Mapper (default: ``Mapper(config)``).
        realtime: True in the node (drops per ``node.queue_policy``, wall-clock timeouts); False offline
            (back-pressure, message-time timeouts only, deterministic).
        on_warning: Receives rate-limited warnings (default: the ``gem_occ_ros.pipeline`` logger).
        clock: Monotonic wall clock (s) of the realtime timeouts and the warning periods.
    """

    def __init__(
        self,
        config: MapperConfig,
        *,
        mapper: Mapper | None = None,
        realtime: bool = True,
        on_warning: Callable[[str], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.config = config
        nc = config.node
        self.realtime = realtime
        self._clock = clock
        self._warn = RateLimitedLog(on_warning or _log.warning, period=nc.warn_period, clock=clock)
        self._counters = Counters(self._warn)
        self.tf = TransformBuffer(cache_time=nc.tf_cache_time, tolerance=nc.tf_tolerance)
        self._map = MapAccess(
            config,
            mapper=mapper if mapper is not None else _make_mapper(config),
            tf=self.tf,
            tf_lock=self._counters.lock,
            clock=clock,
        )
        self.map_lock: threading.RLock = self._map.lock
        """Held while the map changes or is read: queries never see a half-integrated frame."""
        self._queue = FrameQueue(nc, realtime=realtime, counters=self._counters, map_access=self._map)
        self._ingest = Ingest(
            config, tf=self.tf, counters=self._counters, push=self._queue.push, now=self._now, reset=self.reset
        )

    def _now(self) -> float | None:
        return self._clock() if self.realtime else None

    # ----------------------------------------------------------------- inputs
    @property
    def sync(self) -> StampSynchronizer:
        """The stream synchronizer."""
        return self._ingest.sync

    @property
    def last_pose(self) -> np.ndarray | None:
        """T_map_cam of the newest synchronized frame (centre of the local publish scope)."""
        return self._ingest.last_pose

    @property
    def last_stamp_ns(self) -> int:
        """Stamp (ns) of the newest synchronized frame."""
        return self._ingest.last_stamp_ns

    def on_image(self, camera: str, msg: RosMessage) -> None:
        """Colour image (rgb8, bgr8, mono8 ...) of ``camera``."""
        self._ingest.add(camera, "image", msg)

    def on_camera_info(self, camera: str, msg: RosMessage) -> None:
        """CameraInfo of ``camera``."""
        self._ingest.add(camera, "camera_info", msg)

    def on_pose(self, camera: str, msg: RosMessage) -> None:
        """The pose of ``camera``: PoseStamped of its optical frame in the map frame (``pose_source: topic``), or
        Odometry of the robot in the map frame (``pose_source: odom``; the camera's offset from /tf)."""
        self._ingest.add(camera, "pose", msg)

    def on_depth(self, camera: str, msg: RosMessage) -> None:
        """Depth of ``camera``: an Image (32FC1 m, 16UC1 in units of 1/``node.depth_scale`` m) or image_transport's
        compressedDepth CompressedImage."""
        self._ingest.add(camera, "depth", msg)

    def on_semantic(self, camera: str, msg: RosMessage) -> None:
        """Label image (mono8 / 8UC1) of ``camera``."""
        self._ingest.add(camera, "semantic", msg)

    def on_stream(self, camera: str, stream: str, msg: RosMessage) -> None:
        """Any camera stream by name (one of :data:`gem_occ_ros.sync.STREAMS`)."""
        self._ingest.add(camera, stream, msg)

    def on_tf(self, msg: RosMessage, *, static: bool = False) -> None:
        """A tf2_msgs/TFMessage from /tf (``static=False``) or /tf_static (``static=True``)."""
        self._ingest.on_tf(msg, static=static)

    def poll(self) -> None:
        """Apply wall-clock timeouts (the node calls this periodically; a no-op offline)."""
        if self.realtime:
            self._ingest.poll()

    def flush(self) -> None:
        """Decide every frame still waiting for streams with what has arrived (end of input)."""
        self._ingest.flush()

    # ------------------------------------------------------------- processing
    def warm_up(self) -> float:
        """Run every kernel once on a tiny synthetic two-room scene in a throw-away Mapper; returns the seconds.

        See :mod:`gem_occ_ros.pipeline.warm_up`; a failure is a warning (kernels then compile on first use).
        """
        t0 = time.perf_counter()
        try:
            run_warm_up(self._map.mapper, self.config)
        except Exception as exc:  # only an optimisation: a mapper that cannot warm up still runs
            self._warn("warm_up", f"kernel warm-up failed, kernels compile on first use: {type(exc).__name__}: {exc}")
        return time.perf_counter() - t0

    def process_next(self, timeout: float | None = 0.0) -> bool:
        """Integrate the oldest queued frame; returns False when none came within ``timeout`` seconds.

        Args:
            timeout: 0 = do not wait, None = wait until a frame or :meth:`wake`.
        """
        return self._queue.process_next(timeout)

    def drain(self) -> int:
        """Flush the synchronizer and integrate every queued frame; returns how many were processed."""
        self.flush()
        n = 0
        while self.process_next(0.0):
            n += 1
        return n

    def wake(self) -> None:
        """Wake a worker blocked in :meth:`process_next` (at shutdown)."""
        self._queue.wake()

    def discard_queued(self, reason: str = "shutdown") -> int:
        """Drop (and count) every queued frame; returns how many."""
        return self._queue.discard(reason)

    @property
    def busy(self) -> bool:
        """True while a frame is being integrated."""
        return self._queue.busy

    # ------------------------------------------------------------------ map access
    @property
    def mapper(self) -> Mapper:
        """The current Mapper (replaced by :meth:`load`); hold :attr:`map_lock` while using it."""
        return self._map.mapper

    def locked_mapper(self) -> AbstractContextManager[Mapper]:
        """``with pipeline.locked_mapper() as m:`` — the Mapper, with no integrate running meanwhile."""
        return self._map.locked()

    @property
    def map_version(self) -> int:
        """Increments whenever the map changes."""
        return self._map.version

    def transform_to_map(self, points: np.ndarray, frame_id: str, stamp_ns: int = 0) -> np.ndarray:
        """Points (N, 3) in ``frame_id`` at ``stamp_ns`` (0 = latest) to the map frame via the TF buffer.

        Raises:
            InputError: the frame is not the map frame and no transform is available.
        """
        return self._map.transform_to_map(points, frame_id, stamp_ns)

    def query(self, points: np.ndarray, *, frame_id: str = "", stamp_ns: int = 0) -> QueryResult:
        """Occupancy at (N, 3) points given in ``frame_id`` (empty = map frame)."""
        return self._map.query(points, frame_id=frame_id, stamp_ns=stamp_ns)

    def query_box(
        self, bbox_min: np.ndarray, bbox_max: np.ndarray, resolution: float, *, frame_id: str = "", stamp_ns: int = 0
    ) -> tuple[tuple[int, int, int], QueryResult]:
        """Dense box query; cell (i, j, k) has centre bbox_min + (i+0.5, j+0.5, k+0.5) * resolution.

        A box in another frame is axis-aligned in that frame; its cell centres are transformed and queried.
        """
        return self._map.query_box(bbox_min, bbox_max, resolution, frame_id=frame_id, stamp_ns=stamp_ns)

    def box_cells(self, bbox_min: np.ndarray, bbox_max: np.ndarray, resolution: float) -> int:
        """Cells a box query would have (for size limits before any allocation)."""
        return self._map.box_cells(bbox_min, bbox_max, resolution)

    def map_bounds(self) -> Box | None:
        """(min, max) corners of the map, or None while it is empty."""
        return self._map.bounds()

    def publish_box(self) -> Box | None:
        """The box of ``node.publish_scope`` (cropped to ``node.max_publish_cells``), or None if nothing to show."""
        return self._map.publish_box(self.last_pose)

    def occupied_voxels(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Occupied cells of the publish scope: centres (N, 3) float32, labels (N,) uint8, p_occ (N,) float32."""
        return self._map.occupied_voxels(self.last_pose)

    def occupancy_grid(self) -> Grid2D | None:
        """The grid of ``node.grid_scope`` around the newest camera (or of the whole map), None when off or empty.

        The band ``node.grid_min_z`` .. ``grid_max_z`` projected: 100 obstacle, 0 free, -1 unknown
        (:mod:`gem_occ_ros.occupancy_grid`).
        """
        return self._map.occupancy_grid(self.last_pose)

    def submaps(self) -> list[SubmapNode]:
        """Submaps of the hierarchy; without one, a single submap spanning the map."""
        return self.submap_graph()[0]

    def submap_graph(self) -> SubmapGraph:
        """(submaps, edges, active submap id) of the building graph; one submap until the hierarchy has more."""
        return self._map.submap_graph(self.last_stamp_ns)

    def save(self, path: str | Path) -> None:
        """Save the map (consistent: no integrate runs while writing)."""
        self._map.save(path)

    def load(self, path: str | Path) -> None:
        """Replace the map by the one in ``path``; on any error the current map is kept."""
        self._map.load(path)

    def reset(self) -> None:
        """Empty the map and forget queued frames (counted as ``reset``)."""
        self.discard_queued("reset")
        self._map.reset()

    # ------------------------------------------------------------------ settings
    def update_settings(self, values: Mapping[str, object]) -> None:
        """Change run-time settings by dotted name (``{"node.local_radius": 2.0}``) in the configuration the parts
        share; the values are already checked as a whole (the node's parameter service does it).

        The outputs read their settings without a lock, so the grid's band moves with its bottom below its top
        at every step: the top first when the new band lies above the old one.
        """
        bottom = values.get("node.grid_min_z")
        rises = isinstance(bottom, float) and bottom >= self.config.node.grid_max_z
        last = "node.grid_min_z" if rises else "node.grid_max_z"
        for name in sorted(values, key=lambda n: n == last):
            *parents, leaf = name.split(".")
            section: object = self.config
            for p in parents:
                section = getattr(section, p)
            setattr(section, leaf, values[name])

    # ------------------------------------------------------------------ stats
    def stats(self) -> PipelineStats:
        """A snapshot of the counters."""
        n, mb = self._map.size()
        c = self._counters
        with c.lock:
            lat = list(c.latencies)
            stages = list(c.stage_ms)
            frame_parts = {"convert": list(c.convert_ms)}
            frame_parts |= {k: [f[k] for f in c.frame_ms] for k in ("queued", "worker_off_cpu")}
            return PipelineStats(
                received=dict(c.received),
                frames_synced=c.frames_synced,
                integrated=c.integrated,
                drops=dict(c.drops),
                unused_messages=dict(self.sync.unused),
                missing_optional=dict(self.sync.missing),
                partial_groups=self.sync.partial_groups,
                queue_length=len(self._queue),
                latency_last=lat[-1] if lat else 0.0,
                latency_mean=float(np.mean(lat)) if lat else 0.0,
                latency_max=max(lat) if lat else 0.0,
                num_gaussians=n,
                memory_mb=mb,
                map_version=self._map.version,
                stage_ms={k: sum(st.get(k, 0.0) for st in stages) / len(stages) for k in sorted(set().union(*stages))},
                frame_ms={k: float(np.mean(v)) for k, v in frame_parts.items() if v},
                reads=self._map.read_counts(),
            )
