"""The one data path from ROS messages to the map, shared by ``gem_occ_node`` and ``gem-occ replay``.

No rclpy here: messages are duck-typed (rclpy objects or rosbags-deserialized ones) and converted with
``msg_adapters``. The node calls the ``on_*`` methods from its subscription callbacks (they only
synchronize and enqueue) and :meth:`MappingPipeline.process_next` from a worker thread; the offline
replay calls the same ``on_*`` methods and then :meth:`MappingPipeline.drain`, so replay runs exactly
the node's synchronization, conversion and integration code.

Offline (``realtime=False``) the queue applies back-pressure (the oldest frame is integrated inline
when the queue is full) instead of dropping, and timeouts run in message time only: replaying one
bag twice gives the same map.
"""

from __future__ import annotations

import contextlib
import copy
import logging
import math
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import msg_adapters as ma
from gem_occ_ros.config import MapperConfig
from gem_occ_ros.errors import GemOccError, InputError
from gem_occ_ros.hierarchy.graph import SubmapNode
from gem_occ_ros.labels import STATE_OCCUPIED
from gem_occ_ros.sync import CameraFrame, StampSynchronizer, SyncedGroup
from gem_occ_ros.tf_buffer import TransformBuffer, TransformError
from gem_occ_ros.types import Observation, ObservationGroup, QueryResult

__all__ = ["MappingPipeline", "PipelineStats", "RateLimitedLog"]

_NS = 1_000_000_000
_log = logging.getLogger("gem_occ_ros.pipeline")


class RateLimitedLog:
    """Emit a message per key at most once per ``period`` seconds, saying how many were suppressed."""

    def __init__(self, emit: Callable[[str], None], *, period: float = 5.0, clock=time.monotonic) -> None:
        self._emit, self._period, self._clock = emit, period, clock
        self._last: dict[str, float] = {}
        self._suppressed: Counter[str] = Counter()

    def __call__(self, key: str, message: str) -> None:
        now = self._clock()
        last = self._last.get(key)
        if last is not None and now - last < self._period:
            self._suppressed[key] += 1
            return
        n = self._suppressed.pop(key, 0)
        self._last[key] = now
        self._emit(
            message + (f" ({n} more like this in the last {now - last:.0f} s)" if n and last is not None else "")
        )


@dataclass
class PipelineStats:
    """A consistent snapshot of the pipeline counters (for /diagnostics and summaries).

    Attributes:
        received: Messages received by ``camera/stream`` (and ``tf`` / ``tf_static``).
        frames_synced: Frames (observations or groups) that left the synchronizer.
        integrated: Frames integrated into the map.
        drops: Dropped frames by reason.
        unused_messages: Stream messages that never matched an image, by stream.
        missing_optional: Frames that went on without an optional stream, by stream.
        partial_groups: Groups integrated without every camera.
        queue_length: Frames waiting for the worker.
        latency_last / latency_mean / latency_max: Integrate time (s) over the recent window.
        num_gaussians: Gaussians in the map.
        memory_mb: Map memory (MB).
        map_version: Increments on every change of the map (integrate, reset, load).
    """

    received: dict[str, int]
    frames_synced: int
    integrated: int
    drops: dict[str, int]
    unused_messages: dict[str, int]
    missing_optional: dict[str, int]
    partial_groups: int
    queue_length: int
    latency_last: float
    latency_mean: float
    latency_max: float
    num_gaussians: int
    memory_mb: float
    map_version: int

    @property
    def dropped(self) -> int:
        """Total dropped frames."""
        return sum(self.drops.values())


def _unique_cells(ijk: np.ndarray) -> np.ndarray:
    """Rows of the (N, 3) non-negative cell indices ``ijk``, deduplicated in lexicographic order.

    Same result as ``np.unique(ijk, axis=0)``, which sorts rows as void records: 92 ms for 48k rows against
    8 ms for one int64 key per row (measured on the 225k-Gaussian demo map), in the publish timer, where it
    also holds the GIL the integrating worker needs.
    """
    from gem_occ_ros.core.spatial_hash import pack_keys, unpack_keys

    # Packed keys sort x-major like the rows do, within their range of ±2^20 cells.
    if ijk.shape[0] == 0 or int(ijk.max()) >= 1 << 20:
        return np.unique(ijk.reshape(-1, 3), axis=0)
    return unpack_keys(np.unique(pack_keys(ijk)))


def _make_mapper(config: MapperConfig) -> Any:
    # Imported here: the core pulls in numba, which tests of the synchronizer never need.
    from gem_occ_ros.mapper import Mapper

    return Mapper(config)


def _load_mapper(path: Path, current: Any) -> Any:
    from gem_occ_ros.mapper import load_map

    # Keep the running predictor (weights already loaded); the map brings its own core configuration.
    predictor = getattr(current, "predictor", None)
    return load_map(path, predictor=predictor) if predictor is not None else load_map(path)


class MappingPipeline:
    """Synchronizes camera streams, queues observations and integrates them into a Mapper.

    Args:
        config: The whole configuration (cameras, pose_source, map_frame and the ``node`` section are used
            here; the mapper gets the rest).
        mapper: An existing Mapper (default: ``Mapper(config)``).
        realtime: True in the node (drops per ``node.queue_policy``, wall-clock timeouts); False offline
            (back-pressure, message-time timeouts only, deterministic).
        on_warning: Receives rate-limited warnings (default: the ``gem_occ_ros.pipeline`` logger).
        clock: Monotonic wall clock (s), replaceable in tests.
    """

    def __init__(
        self,
        config: MapperConfig,
        *,
        mapper: Any = None,
        realtime: bool = True,
        on_warning: Callable[[str], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.config = config
        nc = config.node
        self.realtime = realtime
        self._clock = clock
        self._warn = RateLimitedLog(on_warning or _log.warning, period=nc.warn_period, clock=clock)
        self.map_lock = threading.RLock()
        """Held while the map changes or is read: queries never see a half-integrated frame."""
        self._in_lock = threading.RLock()
        self._ready = threading.Condition(self._in_lock)
        self._mapper = mapper if mapper is not None else _make_mapper(config)
        self.tf = TransformBuffer(cache_time=nc.tf_cache_time, tolerance=nc.tf_tolerance)
        self.sync = StampSynchronizer(
            config.cameras,
            slop=nc.sync_slop,
            timeout=nc.sync_timeout,
            optional_timeout=nc.optional_timeout,
            idle_timeout=nc.stream_idle_timeout,
            camera_info_latest=nc.camera_info_latest,
            max_pending=nc.max_pending,
            pose_lookup=self._tf_pose if config.pose_source == "tf" else None,
            on_drop=self._on_sync_drop,
        )
        self._queue: deque[Observation | ObservationGroup] = deque()
        self._drops: Counter[str] = Counter()
        self._received: Counter[str] = Counter()
        self._frames_synced = 0
        self._integrated = 0
        self._latencies: deque[float] = deque(maxlen=100)
        self._map_version = 0
        self._busy = False
        self.last_pose: np.ndarray | None = None
        """T_map_cam of the newest synchronized frame (centre of the local publish scope)."""
        self.last_stamp_ns = 0

    # ----------------------------------------------------------------- inputs
    def on_image(self, camera: str, msg: Any) -> None:
        """Colour image (rgb8, bgr8, mono8 ...) of ``camera``."""
        self._add(camera, "image", msg)

    def on_camera_info(self, camera: str, msg: Any) -> None:
        """CameraInfo of ``camera``."""
        self._add(camera, "camera_info", msg)

    def on_pose(self, camera: str, msg: Any) -> None:
        """PoseStamped of the optical frame of ``camera`` in the map frame (``pose_source: topic``)."""
        self._add(camera, "pose", msg)

    def on_depth(self, camera: str, msg: Any) -> None:
        """Depth image (32FC1 m or 16UC1 mm) of ``camera``."""
        self._add(camera, "depth", msg)

    def on_semantic(self, camera: str, msg: Any) -> None:
        """Label image (mono8 / 8UC1) of ``camera``."""
        self._add(camera, "semantic", msg)

    def on_tf(self, msg: Any, *, static: bool = False) -> None:
        """A tf2_msgs/TFMessage from /tf (``static=False``) or /tf_static (``static=True``)."""
        key = "tf_static" if static else "tf"
        newest = None
        with self._in_lock:
            self._received[key] += 1
            for tr in getattr(msg, "transforms", ()):
                try:
                    stamp = ma.stamp_to_ns(tr.header.stamp)
                    t, q = tr.transform.translation, tr.transform.rotation
                    self.tf.set_transform(
                        tr.header.frame_id,
                        tr.child_frame_id,
                        stamp,
                        (t.x, t.y, t.z),
                        (q.x, q.y, q.z, q.w),
                        static=static,
                    )
                except (GemOccError, AttributeError, TypeError) as exc:
                    self._warn(f"bad_{key}", f"{key}: ignored a transform: {exc}")
                    continue
                if not static:
                    newest = stamp if newest is None else max(newest, stamp)
            if self.config.pose_source == "tf":
                # New transforms may complete frames waiting for their pose (static ones at any time).
                if newest is not None:
                    self._enqueue_groups(self.sync.advance(newest, now=self._now()))
                else:
                    self._enqueue_groups(self.sync.poll(self._now()))

    def on_stream(self, camera: str, stream: str, msg: Any) -> None:
        """Any camera stream by name (``image``, ``camera_info``, ``pose``, ``depth``, ``semantic``)."""
        self._add(camera, stream, msg)

    def poll(self) -> None:
        """Apply wall-clock timeouts (the node calls this periodically; a no-op offline)."""
        if not self.realtime:
            return
        with self._in_lock:
            self._enqueue_groups(self.sync.poll(self._now()))

    def flush(self) -> None:
        """Decide every frame still waiting for streams with what has arrived (end of input)."""
        with self._in_lock:
            self._enqueue_groups(self.sync.flush())

    def _now(self) -> float | None:
        return self._clock() if self.realtime else None

    def _add(self, camera: str, stream: str, msg: Any) -> None:
        if camera not in self.sync.cameras:
            raise InputError(f"camera {camera!r} is not in cameras {self.sync.cameras}")
        header = getattr(msg, "header", None)
        try:
            stamp = ma.stamp_to_ns(header.stamp)
            frame_id = str(header.frame_id)
        except (GemOccError, AttributeError) as exc:
            with self._in_lock:
                self._received[f"{camera}/{stream}"] += 1
                self._count_drop("bad_message", f"{camera}/{stream}: message without a usable header ({exc})")
            return
        with self._in_lock:
            self._received[f"{camera}/{stream}"] += 1
            groups = self.sync.add(camera, stream, msg, stamp, frame_id=frame_id, now=self._now())
            self._enqueue_groups(groups)

    # ------------------------------------------------------------ sync -> queue
    def _tf_pose(self, frame_id: str, stamp_ns: int) -> np.ndarray:
        if not frame_id:
            raise TransformError("image has an empty header.frame_id: no camera frame to look up in TF")
        return self.tf.lookup(self.config.map_frame, frame_id, stamp_ns)

    def _on_sync_drop(self, reason: str, camera: str, detail: str) -> None:
        self._drops[reason] += 1
        self._warn(reason, f"dropped a frame of {camera} ({reason}): {detail}")

    def _count_drop(self, reason: str, detail: str, n: int = 1) -> None:
        self._drops[reason] += n
        self._warn(reason, f"dropped {n} frame(s) ({reason}): {detail}")

    def _build(self, frame: CameraFrame) -> Observation:
        rgb = ma.image_to_rgb(frame.image)
        K = ma.camera_info_to_K(frame.camera_info)
        if self.config.pose_source == "tf":
            T = frame.pose
        else:
            pose_frame = str(frame.pose.header.frame_id).lstrip("/")
            if pose_frame not in ("", self.config.map_frame):
                raise InputError(
                    f"pose: header.frame_id is {pose_frame!r}, expected the map frame {self.config.map_frame!r}"
                )
            T = ma.pose_to_matrix(frame.pose)
        depth = ma.image_to_depth(frame.depth) if frame.depth is not None else None
        sem = ma.image_to_labels(frame.semantic) if frame.semantic is not None else None
        obs = Observation(
            stamp=frame.stamp_ns / _NS, rgb=rgb, K=K, T_world_cam=T, depth=depth, semantic=sem, camera=frame.camera
        )
        return obs.validate()

    def _enqueue_groups(self, groups: list[SyncedGroup]) -> None:
        for g in groups:
            obs: list[Observation] = []
            for f in g.frames:
                try:
                    obs.append(self._build(f))
                except GemOccError as exc:
                    self._count_drop("bad_message", f"{f.camera} at {f.stamp_ns / _NS:.6f} s: {exc}")
            if not obs:
                continue
            item: Observation | ObservationGroup = obs[0] if len(self.config.cameras) == 1 else ObservationGroup(obs)
            self.last_pose = obs[0].T_world_cam
            self.last_stamp_ns = g.stamp_ns
            self._frames_synced += 1
            self._push(item)

    def _push(self, item: Observation | ObservationGroup) -> None:
        nc = self.config.node
        if not self.realtime:
            # Back-pressure: integrate inline rather than drop, so replay is complete and deterministic.
            while len(self._queue) >= nc.queue_size:
                self._integrate(self._queue.popleft())
        elif nc.queue_policy == "keep_latest" and self._queue:
            n = len(self._queue)
            self._queue.clear()
            self._count_drop("superseded", f"the worker is busy; {n} waiting frame(s) replaced by a newer one", n)
        elif len(self._queue) >= nc.queue_size:
            old = self._queue.popleft()
            self._count_drop("queue_full", f"the worker is behind; dropped the frame at {old.stamp:.6f} s")
        self._queue.append(item)
        self._ready.notify()

    # ------------------------------------------------------------- processing
    def warm_up(self) -> float:
        """Run every kernel once on a tiny synthetic two-room scene in a throw-away Mapper; returns the seconds.

        The first integrate of a process compiles (or loads from numba's disk cache) the kernels and builds the
        predictor; doing it before the first real frame keeps the first frames from being dropped while the
        worker is stuck. Beyond the first frame, kernels of the hierarchical memory run only once the map has
        rooms: maintenance (merge, compaction), a room leaving the local cache (compact submap, filed free
        space), queries over such a room (splat and raster of its compact arrays, decoded point queries), a
        glimpse into it through a door and its return to the cache. The warm-up drives its throw-away mapper
        through all of these with a configuration that makes them happen within a few frames (segmentation
        every 3 frames, a room leaves the cache 1 frame after its last evidence). Only the configuration's
        periods differ from the real map's: array types, hence the compiled kernels, are the same.
        """
        t0 = time.perf_counter()
        try:
            scratch = type(self._mapper)(
                _warm_up_config(self.config), predictor=getattr(self._mapper, "predictor", None)
            )
            for step in _warm_up_steps():
                if isinstance(step, str):  # queries over both rooms (one of them inactive by then)
                    scratch.query(_WARM_QUERY_POINTS)
                    scratch.query_box(_WARM_BOX[0], _WARM_BOX[1], 0.1)
                    # A box small against the free-space table probes it voxel by voxel (core.free_raster).
                    scratch.query_box(_WARM_SMALL_BOX[0], _WARM_SMALL_BOX[1], 0.05)
                else:
                    scratch.integrate(step)
            scratch.maintain()
            scratch.query(np.zeros((0, 3)))
        except Exception as exc:  # only an optimisation: a mapper that cannot warm up still runs
            self._warn("warm_up", f"kernel warm-up failed, kernels compile on first use: {type(exc).__name__}: {exc}")
        return time.perf_counter() - t0

    def process_next(self, timeout: float | None = 0.0) -> bool:
        """Integrate the oldest queued frame; returns False when none came within ``timeout`` seconds.

        Args:
            timeout: 0 = do not wait, None = wait until a frame or :meth:`wake`.
        """
        with self._in_lock:
            if not self._queue and timeout != 0.0:
                self._ready.wait(timeout)
            if not self._queue:
                return False
            item = self._queue.popleft()
            self._busy = True
        try:
            self._integrate(item)
        finally:
            with self._in_lock:
                self._busy = False
        return True

    def drain(self) -> int:
        """Flush the synchronizer and integrate every queued frame; returns how many were processed."""
        self.flush()
        n = 0
        while self.process_next(0.0):
            n += 1
        return n

    def wake(self) -> None:
        """Wake a worker blocked in :meth:`process_next` (at shutdown)."""
        with self._in_lock:
            self._ready.notify_all()

    def discard_queued(self, reason: str = "shutdown") -> int:
        """Drop (and count) every queued frame; returns how many."""
        with self._in_lock:
            n = len(self._queue)
            self._queue.clear()
            if n:
                self._count_drop(reason, "frames still queued", n)
            return n

    @property
    def busy(self) -> bool:
        """True while a frame is being integrated."""
        return self._busy

    def _integrate(self, item: Observation | ObservationGroup) -> None:
        t0 = time.perf_counter()
        try:
            with self.map_lock:
                self._mapper.integrate(item)
                self._map_version += 1
        except GemOccError as exc:
            with self._in_lock:
                self._count_drop("integrate_error", f"frame at {item.stamp:.6f} s: {exc}")
            return
        except Exception as exc:
            # A bug in one frame must not stop the worker; count it and say so loudly (rate-limited).
            _log.exception("integrating the frame at %.6f s failed", item.stamp)
            with self._in_lock:
                self._count_drop("integrate_error", f"frame at {item.stamp:.6f} s: {type(exc).__name__}: {exc}")
            return
        dt = time.perf_counter() - t0
        with self._in_lock:
            self._integrated += 1
            self._latencies.append(dt)

    # ------------------------------------------------------------------ map access
    @property
    def mapper(self) -> Any:
        """The current Mapper (replaced by :meth:`load`); hold :attr:`map_lock` while using it."""
        return self._mapper

    @contextlib.contextmanager
    def locked_mapper(self) -> Iterator[Any]:
        """``with pipeline.locked_mapper() as m:`` — the Mapper, with no integrate running meanwhile."""
        with self.map_lock:
            yield self._mapper

    @property
    def map_version(self) -> int:
        """Increments whenever the map changes."""
        return self._map_version

    def transform_to_map(self, points: np.ndarray, frame_id: str, stamp_ns: int = 0) -> np.ndarray:
        """Points (N, 3) in ``frame_id`` at ``stamp_ns`` (0 = latest) to the map frame via the TF buffer.

        Raises:
            InputError: the frame is not the map frame and no transform is available.
        """
        frame_id = frame_id.lstrip("/")
        if frame_id in ("", self.config.map_frame):
            return points
        if self.config.pose_source != "tf":
            raise InputError(
                f"frame {frame_id!r} is not the map frame {self.config.map_frame!r}, and without pose_source: tf "
                "the node keeps no TF buffer; send points in the map frame"
            )
        with self._in_lock:
            try:
                T = self.tf.lookup(self.config.map_frame, frame_id, stamp_ns or None)
            except TransformError as exc:
                raise InputError(f"cannot transform from {frame_id!r}: {exc}") from exc
        return points @ T[:3, :3].T + T[:3, 3]

    def query(self, points: np.ndarray, *, frame_id: str = "", stamp_ns: int = 0) -> QueryResult:
        """Occupancy at (N, 3) points given in ``frame_id`` (empty = map frame)."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        pts = self.transform_to_map(pts, frame_id, stamp_ns)
        with self.map_lock:
            return self._mapper.query(pts)

    def query_box(
        self, bbox_min: np.ndarray, bbox_max: np.ndarray, resolution: float, *, frame_id: str = "", stamp_ns: int = 0
    ) -> tuple[tuple[int, int, int], QueryResult]:
        """Dense box query; cell (i, j, k) has centre bbox_min + (i+0.5, j+0.5, k+0.5) * resolution.

        A box in another frame is axis-aligned in that frame; its cell centres are transformed and queried.
        """
        frame_id = frame_id.lstrip("/")
        if frame_id in ("", self.config.map_frame):
            with self.map_lock:
                shape, res = self._mapper.query_box(
                    np.asarray(bbox_min, float), np.asarray(bbox_max, float), resolution
                )
            return tuple(int(v) for v in shape), res  # type: ignore[return-value]
        from gem_occ_ros.core.query import box_centres, box_shape

        shape = box_shape(bbox_min, bbox_max, resolution)
        centres = box_centres(np.asarray(bbox_min, float), shape, resolution)
        return shape, self.query(centres, frame_id=frame_id, stamp_ns=stamp_ns)

    def box_cells(self, bbox_min: np.ndarray, bbox_max: np.ndarray, resolution: float) -> int:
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

    def map_bounds(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(min, max) corners of the map, or None while it is empty or the mapper cannot tell."""
        with self.map_lock:
            m = self._mapper
            fn = getattr(m, "bounds", None)  # test doubles of the mapper may not have one
            b = fn() if callable(fn) else None
        if b is None:
            return None
        lo, hi = (np.asarray(v, dtype=np.float64).reshape(3) for v in b)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))) or np.any(hi < lo):
            return None
        return lo, hi

    def publish_box(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The box of ``node.publish_scope`` (cropped to ``node.max_publish_cells``), or None if nothing to show."""
        nc = self.config.node
        res = nc.publish_resolution
        centre = None if self.last_pose is None else self.last_pose[:3, 3]
        box = None
        if nc.publish_scope in ("map", "submap"):
            box = self._submap_box() if nc.publish_scope == "submap" else None
            box = box or self.map_bounds()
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
            c = centre if centre is not None else 0.5 * (lo + hi)
            half = 0.5 * (hi - lo) * (nc.max_publish_cells / cells) ** (1.0 / 3.0)
            lo, hi = np.maximum(lo, c - half), np.minimum(hi, c + half)
            if np.any(hi <= lo):
                lo, hi = c - half, c + half
        return lo, hi

    def _submap_box(self) -> tuple[np.ndarray, np.ndarray] | None:
        submaps, _, active = self.submap_graph()
        for s in sorted(submaps, key=lambda s: s.id != active):  # the camera's submap first
            if s.id == active or getattr(s, "active", False):
                return np.asarray(s.bounds_min, float), np.asarray(s.bounds_max, float)
        return None

    def occupied_voxels(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Occupied cells of the publish scope: centres (N, 3) float32, labels (N,) uint8, p_occ (N,) float32."""
        box = self.publish_box()
        if box is None:
            return np.zeros((0, 3), np.float32), np.zeros(0, np.uint8), np.zeros(0, np.float32)
        lo, hi = box
        res = self.config.node.publish_resolution
        with self.map_lock:
            fn = getattr(self._mapper, "centres_in_box", None)  # test doubles of the mapper may not have one
            mu = fn(lo, hi) if callable(fn) else None
        if mu is not None:
            # Sparse: occupied cells hold Gaussians (sigma <= mapper.max_sigma < a voxel), so query only the cells
            # of the Gaussian centres in the scope instead of the dense box (1e4 points instead of 1e6 cells).
            keys = _unique_cells(np.floor((mu - lo) / res).astype(np.int64))
            centres = lo + (keys + 0.5) * res
            r = self.query(centres) if len(centres) else None
            if r is None:
                return np.zeros((0, 3), np.float32), np.zeros(0, np.uint8), np.zeros(0, np.float32)
            occ = np.flatnonzero(r.state == STATE_OCCUPIED)
            return centres[occ].astype(np.float32), r.label[occ].astype(np.uint8), r.p_occ[occ].astype(np.float32)
        shape, r = self.query_box(lo, hi, res)
        occ = np.flatnonzero(r.state == STATE_OCCUPIED)
        _, ny, nz = shape
        i, rem = np.divmod(occ, ny * nz)
        j, k = np.divmod(rem, nz)
        xyz = lo + (np.stack([i, j, k], axis=1) + 0.5) * res
        return xyz.astype(np.float32), r.label[occ].astype(np.uint8), r.p_occ[occ].astype(np.float32)

    def _hierarchy_graph(self) -> Any:
        """The hierarchy's BuildingGraph (nodes, edges, active_submap) when the mapper has one, else None."""
        m = self._mapper
        for obj in (m, getattr(m, "hierarchy", None), getattr(m, "memory", None)):
            fn = getattr(obj, "submap_graph", None)
            if callable(fn):
                return fn()
        return None

    def submaps(self) -> list[Any]:
        """Submaps of the hierarchy; without one, a single submap spanning the map."""
        return self.submap_graph()[0]

    def submap_graph(self) -> tuple[list[Any], list[Any], int]:
        """(submaps, edges, active submap id) of the building graph; one submap until the hierarchy has more."""
        with self.map_lock:
            graph = self._hierarchy_graph()
            n = int(getattr(self._mapper, "num_gaussians", 0))
        if graph is not None and list(graph.nodes):
            return list(graph.nodes), list(graph.edges), int(getattr(graph, "active_submap", 0))
        b = self.map_bounds()
        lo, hi = b if b is not None else (np.zeros(3), np.zeros(3))
        anchor = np.eye(4)
        anchor[:3, 3] = 0.5 * (lo + hi)
        single = SubmapNode(
            id=0,
            bounds_min=tuple(float(v) for v in lo),
            bounds_max=tuple(float(v) for v in hi),
            num_gaussians=n,
            anchor=anchor,
            last_update_ns=self.last_stamp_ns,
            active=True,
        )
        return [single], [], 0

    def save(self, path: str | Path) -> None:
        """Save the map (consistent: no integrate runs while writing)."""
        with self.map_lock:
            self._mapper.save(Path(path))

    def load(self, path: str | Path) -> None:
        """Replace the map by the one in ``path``; on any error the current map is kept."""
        new = _load_mapper(Path(path), self._mapper)  # outside the lock: a bad file never touches the map
        with self.map_lock:
            self._mapper = new
            self._map_version += 1

    def reset(self) -> None:
        """Empty the map and forget queued frames (counted as ``reset``)."""
        self.discard_queued("reset")
        with self.map_lock:
            self._mapper.reset()
            self._map_version += 1

    # ------------------------------------------------------------------ stats
    def stats(self) -> PipelineStats:
        """A snapshot of the counters."""
        with self.map_lock:
            n = int(getattr(self._mapper, "num_gaussians", 0))
            mem = getattr(self._mapper, "memory_bytes", None)
            mb = (mem() if callable(mem) else 0) / 1e6
        with self._in_lock:
            lat = list(self._latencies)
            received = dict(self._received)
            return PipelineStats(
                received=received,
                frames_synced=self._frames_synced,
                integrated=self._integrated,
                drops=dict(self._drops),
                unused_messages=dict(self.sync.unused),
                missing_optional=dict(self.sync.missing),
                partial_groups=self.sync.partial_groups,
                queue_length=len(self._queue),
                latency_last=lat[-1] if lat else 0.0,
                latency_mean=float(np.mean(lat)) if lat else 0.0,
                latency_max=max(lat) if lat else 0.0,
                num_gaussians=n,
                memory_mb=mb,
                map_version=self._map_version,
            )


# ---------------------------------------------------------------------------------------------- warm-up scene
_WARM_ROOMS = (
    (np.array([0.0, 0.0, 0.0]), np.array([4.0, 4.0, 2.5])),
    (np.array([4.0, 0.0, 0.0]), np.array([8.0, 4.0, 2.5])),
)
"""Two rooms of the warm-up scene sharing the wall x = 4 m, with a door in it (below)."""
_WARM_DOOR = (np.array([1.7, 0.0]), np.array([2.3, 2.1]))  # (y, z) ranges of the door in the shared wall
_WARM_BOX = (np.array([-0.2, -0.2, -0.2]), np.array([8.2, 4.2, 2.7]))
_WARM_SMALL_BOX = (np.array([1.0, 1.9, 1.0]), np.array([1.2, 2.1, 1.2]))
_WARM_QUERY_POINTS = np.array(
    [[x, 2.0, z] for x in (0.0, 1.0, 2.0, 3.0, 5.0, 6.0, 7.0, 8.0) for z in (0.0, 1.2)]
)  # on the floor and the end walls, and along the camera rows: occupied and free answers in both rooms
# Viewpoints (room index, camera position): room A, then room B long enough for A to leave the cache, the
# queries, a look through the door from B (a glimpse of A), and back to A (A is paged in again).
_WARM_PATH = (
    (0, (2.0, 2.0, 1.2)), (0, (1.5, 2.5, 1.3)), (1, (6.0, 2.0, 1.2)), (1, (6.5, 1.5, 1.2)), (1, (5.5, 2.5, 1.3)),
    "query", (1, (6.0, 2.0, 1.0)), (1, (5.0, 2.0, 1.2)), (0, (2.0, 2.0, 1.2)), (0, (2.5, 1.5, 1.2)), "query",
)  # fmt: skip
# Cube faces (forward, down) in the world (z up); the optical frame is x right, y down, z forward.
_WARM_FACES = (
    ((1, 0, 0), (0, 0, -1)), ((0, -1, 0), (0, 0, -1)), ((-1, 0, 0), (0, 0, -1)), ((0, 1, 0), (0, 0, -1)),
    ((0, 0, 1), (1, 0, 0)), ((0, 0, -1), (-1, 0, 0)),
)  # fmt: skip
_WARM_SIZE = 32  # face side (px)


def _warm_up_config(config: MapperConfig) -> MapperConfig:
    """``config`` with periods that take a throw-away map through every hierarchy step within a few frames."""
    cfg = copy.deepcopy(config)
    cfg.mapper.maintenance_period = 1
    h = cfg.hierarchy
    h.segment_period, h.deactivate_after, h.deactivate_per_frame = 3, 1, 0
    h.min_room_area, h.activate_fraction, h.memory_budget_mb = 0.5, 0.5, 0.0
    h.compact_on_deactivate = True
    return cfg


def _box_exit(o: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ray parameter where rays o + t d (d (N, 3)) leave the box [lo, hi], and the axis they leave through."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(d > 0, (hi - o) / d, np.where(d < 0, (lo - o) / d, np.inf))
    axis = np.argmin(t, axis=1)
    return t[np.arange(len(d)), axis], axis


def _warm_up_view(room: int, cam: np.ndarray, stamp: float) -> ObservationGroup:
    """Six cube faces seen from ``cam`` in room ``room`` of the two-room scene (depth traced exactly)."""
    n = _WARM_SIZE
    f = n / 2.0
    K = np.array([[f, 0.0, (n - 1) / 2.0], [0.0, f, (n - 1) / 2.0], [0.0, 0.0, 1.0]])
    v, u = np.mgrid[0:n, 0:n]
    rays = np.stack([(u - K[0, 2]) / f, (v - K[1, 2]) / f, np.ones((n, n))], axis=-1).reshape(-1, 3)
    other = 1 - room
    obs = []
    for i, (fwd, down) in enumerate(_WARM_FACES):
        z, y = np.array(fwd, float), np.array(down, float)
        R = np.stack([np.cross(y, z), y, z], axis=1)
        d = rays @ R.T  # z = 1 in the camera: the ray parameter is the depth
        t, axis = _box_exit(cam, d, *_WARM_ROOMS[room])
        hit = cam + t[:, None] * d
        door = (axis == 0) & np.all((hit[:, 1:] >= _WARM_DOOR[0]) & (hit[:, 1:] <= _WARM_DOOR[1]), axis=1)
        door &= np.isclose(hit[:, 0], 4.0)
        if door.any():  # through the door: on to the far wall of the other room
            t2, axis2 = _box_exit(cam, d[door], *_WARM_ROOMS[other])
            t[door], axis[door] = t2, axis2
            hit[door] = cam + t2[:, None] * d[door]
        sem = np.where(axis == 2, np.where(d[:, 2] > 0, 1, 2), 3).astype(np.uint8)  # ceiling, floor, wall
        sem[(axis == 2) & (d[:, 2] < 0) & (np.abs(hit[:, 0] - 2.0 - 4.0 * room) < 0.4)] = 8  # a "table" mark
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


def _warm_up_steps() -> Iterator[ObservationGroup | Observation | str]:
    """The warm-up sequence: groups along ``_WARM_PATH``, ``"query"`` marks, then one single-camera frame."""
    k = 0
    for item in _WARM_PATH:
        if isinstance(item, str):
            yield item
            continue
        room, cam = item
        k += 1
        yield _warm_up_view(room, np.asarray(cam, float), 0.1 * k)
    last = _warm_up_view(0, np.array([2.0, 2.0, 1.2]), 0.1 * (k + 1))
    yield last.observations[0]  # a plain Observation (one camera) takes the same kernels through its own path
