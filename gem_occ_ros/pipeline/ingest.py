"""Ingest: camera streams and TF in, synchronized and converted observations out (no rclpy).

Messages are duck-typed (rclpy objects or rosbags-deserialized ones) and converted with ``msg_adapters``.
Every input method only synchronizes, converts and hands the frames on; the worker integrates them.

Colour and labels may be sensor_msgs/Image or CompressedImage, depth an Image or image_transport's
compressedDepth (``msg_adapters`` tells them apart). The pose of a frame is, by ``pose_source``: a PoseStamped
of the optical frame (topic); a nav_msgs/Odometry of a robot frame, composed with the TF from its
``child_frame_id`` to the image's frame (odom); or a TF lookup map -> image frame (tf).

Bad input never raises out of the input methods and never reaches the map: each frame or message that cannot be
used is dropped and counted by reason (:data:`gem_occ_ros.pipeline.stats.DROP_REASONS`) with a rate-limited warning.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, TypeAlias

import numpy as np

import msg_adapters as ma
from gem_occ_ros.config import MapperConfig
from gem_occ_ros.errors import GemOccError, InputError
from gem_occ_ros.label_map import TABLE_SIZE, apply_label_map, load_label_map
from gem_occ_ros.labels import CLASS_IDS, EMPTY, IGNORE
from gem_occ_ros.pipeline.stats import Counters
from gem_occ_ros.sync import CameraFrame, StampSynchronizer, SyncedGroup
from gem_occ_ros.tf_buffer import TransformBuffer, TransformError
from gem_occ_ros.types import Observation, ObservationGroup
from gem_occ_ros.units import NS_PER_S

__all__ = ["Ingest", "RosMessage"]

RosMessage: TypeAlias = Any
"""A ROS message of either flavour (rclpy or rosbags); neither ships type stubs, ``msg_adapters`` checks them."""

_VALID_LABELS = np.zeros(TABLE_SIZE, dtype=bool)
_VALID_LABELS[[EMPTY, *CLASS_IDS, IGNORE]] = True
"""Which uint8 label ids belong to the label set (0 empty, the classes, 255 unknown)."""


class _RejectedError(InputError):
    """A frame that cannot be used, with the drop reason it is counted under."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


def _read_reason(exc: ma.AdapterError, default: str) -> str:
    """The drop reason of an adapter's error: the field it names, else the stream's ``default``."""
    field = exc.field
    if field.endswith((".encoding", ".format")):
        return "bad_encoding"
    if field.endswith(".step"):
        return "bad_step"
    return default


class Ingest:
    """Synchronizes the camera streams (and TF), converts each synchronized frame and hands it to ``push``.

    Args:
        config: The whole configuration (cameras, pose_source, map_frame and the ``node`` section are used).
        tf: The TF buffer to fill from /tf and /tf_static (and to look camera poses up in).
        counters: Counted into under ``counters.lock``, which every method holds while it works.
        push: Receives each frame (an Observation, or an ObservationGroup with several cameras); called with
            ``counters.lock`` held.
        now: Wall-clock time (s) for the synchronizer's timeouts, or None for message time only.
        reset: Empties the map (and what is queued for it) when stamps go backwards and ``node.stamp_backwards``
            is ``reset``; called without ``counters.lock`` held.
    """

    def __init__(
        self,
        config: MapperConfig,
        *,
        tf: TransformBuffer,
        counters: Counters,
        push: Callable[[Observation | ObservationGroup], None],
        now: Callable[[], float | None],
        reset: Callable[[], None] | None = None,
    ) -> None:
        self.config = config
        self._reset = reset
        nc = config.node
        self.tf = tf
        self._counters = counters
        self._push = push
        self._now = now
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
            required=("depth",) if config.predictor.needs_depth else (),
        )
        self.last_pose: np.ndarray | None = None
        """T_map_cam of the newest synchronized frame (centre of the local publish scope)."""
        self.last_stamp_ns = 0
        self.label_table: np.ndarray | None = load_label_map(nc.label_map) if nc.label_map else None
        """The (256,) lookup of ``node.label_map`` applied to every semantic image, or None (labels as given)."""
        self._newest: dict[tuple[str, str], int] = {}
        """Newest stamp (ns) by (camera, stream): each stream is expected in stamp order."""
        self._previous: dict[str, tuple[int, np.ndarray]] = {}
        """Per camera: (stamp ns, position in the map) of its newest frame handed on (the pose-jump reference)."""

    def add(self, camera: str, stream: str, msg: RosMessage) -> None:
        """A message of ``stream`` (one of :data:`gem_occ_ros.sync.STREAMS`) of ``camera``."""
        c = self._counters
        if camera not in self.sync.cameras:
            with c.lock:
                c.received[f"{camera}/{stream}"] += 1
                c.drop("unknown_camera", f"a {stream} message of camera {camera!r}, not in cameras {self.sync.cameras}")
            return
        header: Any = getattr(msg, "header", None)
        try:
            stamp = ma.stamp_to_ns(header.stamp)
            frame_id = str(header.frame_id)
        except (GemOccError, AttributeError) as exc:
            with c.lock:
                c.received[f"{camera}/{stream}"] += 1
                c.drop("bad_message", f"{camera}/{stream}: message without a usable header ({exc})")
            return
        with c.lock:
            c.received[f"{camera}/{stream}"] += 1
            newest = self._newest.get((camera, stream))
            if newest is None or stamp >= newest:
                self._add_locked(camera, stream, msg, stamp, frame_id)
                return
            if self.config.node.stamp_backwards == "reject":
                if stream == "image":
                    c.drop(
                        "stamp_backwards",
                        f"{camera}: image at {stamp / NS_PER_S:.6f} s is older than the newest, "
                        f"{newest / NS_PER_S:.6f} s (node.stamp_backwards: reject)",
                    )
                else:  # matches no image still to come; the synchronizer counts it unused
                    self._add_locked(camera, stream, msg, stamp, frame_id)
                return
            self._newest.clear()  # under the lock: a message of another thread does not start a second reset
        # Any stream of a camera going back is a new run (a restarted bag or simulation): reset on its first message,
        # so that none of the new run's first frame is lost.
        self._reset_input(f"{camera}/{stream}", stamp, newest)
        with c.lock:
            self._add_locked(camera, stream, msg, stamp, frame_id)

    def _add_locked(self, camera: str, stream: str, msg: RosMessage, stamp: int, frame_id: str) -> None:
        key = (camera, stream)
        self._newest[key] = max(stamp, self._newest.get(key, stamp))
        groups = self.sync.add(camera, stream, msg, stamp, frame_id=frame_id, now=self._now())
        self._enqueue_groups(groups)

    def _reset_input(self, what: str, stamp: int, newest: int) -> None:
        """Stamps went backwards with ``node.stamp_backwards: reset``: a new run starts with an empty map."""
        c = self._counters
        with c.lock:
            c.warn(
                "stamp_backwards",
                f"{what}: a message at {stamp / NS_PER_S:.6f} s is older than the newest, {newest / NS_PER_S:.6f} s: "
                "resetting the map and the /tf history, keeping /tf_static (node.stamp_backwards: reset)",
            )
        if self._reset is not None:
            self._reset()  # takes the map lock: outside the input lock, as the worker takes them
        with c.lock:
            self.tf.clear_dynamic()
            self.sync.reset()
            self._previous.clear()
            self.last_pose = None
            self.last_stamp_ns = 0

    def on_tf(self, msg: RosMessage, *, static: bool = False) -> None:
        """A tf2_msgs/TFMessage from /tf (``static=False``) or /tf_static (``static=True``)."""
        key = "tf_static" if static else "tf"
        c = self._counters
        newest = None
        with c.lock:
            c.received[key] += 1
            try:
                transforms = list(getattr(msg, "transforms", ()))
            except TypeError as exc:
                c.warn(f"bad_{key}", f"{key}: ignored a message whose transforms are not a list: {exc}")
                transforms = []
            for tr in transforms:
                try:
                    stamp = ma.stamp_to_ns(tr.header.stamp)
                    t, q = tr.transform.translation, tr.transform.rotation
                    self.tf.set_transform(
                        tr.header.frame_id,
                        tr.child_frame_id,
                        stamp,
                        np.array((t.x, t.y, t.z), dtype=np.float64),
                        np.array((q.x, q.y, q.z, q.w), dtype=np.float64),
                        static=static,
                    )
                except (GemOccError, AttributeError, TypeError, ValueError, OverflowError) as exc:
                    c.warn(f"bad_{key}", f"{key}: ignored a transform: {exc}")
                    continue
                if not static:
                    newest = stamp if newest is None else max(newest, stamp)
            if self.config.pose_source == "tf":
                # New transforms may complete frames waiting for their pose (static ones at any time).
                if newest is not None:
                    self._enqueue_groups(self.sync.advance(newest, now=self._now()))
                else:
                    self._enqueue_groups(self.sync.poll(self._now()))

    def poll(self) -> None:
        """Apply the synchronizer's wall-clock timeouts."""
        with self._counters.lock:
            self._enqueue_groups(self.sync.poll(self._now()))

    def flush(self) -> None:
        """Decide every frame still waiting for streams with what has arrived (end of input)."""
        with self._counters.lock:
            self._enqueue_groups(self.sync.flush())

    def _tf_pose(self, frame_id: str, stamp_ns: int) -> np.ndarray:
        if not frame_id:
            raise TransformError("image has an empty header.frame_id: no camera frame to look up in TF")
        return self.tf.lookup(self.config.map_frame, frame_id, stamp_ns)

    def _on_sync_drop(self, reason: str, camera: str, detail: str) -> None:
        c = self._counters
        c.drops[reason] += 1
        c.warn(reason, f"dropped a frame of {camera} ({reason}): {detail}")

    def _check_map_frame(self, pose: RosMessage, what: str) -> None:
        pose_frame = str(pose.header.frame_id).lstrip("/")
        if pose_frame not in ("", self.config.map_frame):
            raise InputError(
                f"{what}: header.frame_id is {pose_frame!r}, expected the map frame {self.config.map_frame!r}"
            )

    def _odom_pose(self, frame: CameraFrame) -> np.ndarray:
        """T_map_cam of an Odometry pose: T_map_child, then TF child -> the image's frame (static or at the stamp)."""
        odom = frame.pose
        self._check_map_frame(odom, "odometry")
        T_map_child = ma.odometry_to_matrix(odom)
        child = str(odom.child_frame_id).lstrip("/")
        image_frame = frame.frame_id.lstrip("/")
        if child in ("", image_frame):
            return T_map_child
        if not image_frame:
            raise TransformError(
                f"image has an empty header.frame_id: no camera frame to relate to the odometry's {child!r}"
            )
        try:
            T_child_cam = self.tf.lookup(child, image_frame, frame.stamp_ns)
        except TransformError as exc:
            raise TransformError(
                f"no TF from the odometry's child {child!r} to the image's {image_frame!r}: {exc}"
            ) from exc
        return T_map_child @ T_child_cam

    def _build(self, frame: CameraFrame) -> Observation:
        """The frame's Observation; raises _RejectedError (with its drop reason) or GemOccError on bad input."""
        nc = self.config.node
        try:
            rgb = ma.image_to_rgb(frame.image)
        except ma.AdapterError as exc:
            raise _RejectedError(_read_reason(exc, "bad_message"), f"image: {exc}") from exc
        try:
            intrinsics = ma.camera_info_to_intrinsics(frame.camera_info)
        except ma.AdapterError as exc:
            raise _RejectedError("bad_intrinsics", f"camera_info: {exc}") from exc
        h, w = rgb.shape[:2]
        if intrinsics.size != (w, h):
            raise _RejectedError(
                "size_mismatch", f"image is {w}x{h}, camera_info says {intrinsics.width}x{intrinsics.height}"
            )
        T = self._pose(frame)
        depth = self._depth(frame, (h, w)) if frame.depth is not None else None
        sem = self._labels(frame, (h, w)) if frame.semantic is not None else None
        obs = Observation(
            stamp=frame.stamp_ns / NS_PER_S,
            rgb=rgb,
            K=intrinsics.K,
            T_world_cam=T,
            depth=depth,
            semantic=sem,
            camera=frame.camera,
        )
        obs.validate()
        self._check_speed(frame, obs.T_world_cam, nc.max_pose_speed)
        return obs

    def _pose(self, frame: CameraFrame) -> np.ndarray:
        if self.config.pose_source == "tf":
            T: np.ndarray = frame.pose
            return T
        try:
            if self.config.pose_source == "odom":
                return self._odom_pose(frame)
            self._check_map_frame(frame.pose, "pose")
            return ma.pose_to_matrix(frame.pose)
        except ma.AdapterError as exc:
            raise _RejectedError("bad_pose", f"pose: {exc}") from exc

    def _depth(self, frame: CameraFrame, shape: tuple[int, int]) -> np.ndarray:
        try:
            depth = ma.image_to_depth(frame.depth, depth_scale=self.config.node.depth_scale)
        except ma.AdapterError as exc:
            raise _RejectedError(_read_reason(exc, "bad_message"), f"depth: {exc}") from exc
        if depth.shape != shape:
            raise _RejectedError(
                "size_mismatch", f"depth is {depth.shape[1]}x{depth.shape[0]}, the image {shape[1]}x{shape[0]}"
            )
        negative = depth < 0
        if negative.any():
            depth = np.where(negative, np.float32(0.0), depth)  # an invalid pixel, as 0 is
        if not np.any(np.isfinite(depth) & (depth > 0)):
            raise _RejectedError("bad_depth", "depth has no valid pixel (every one is 0, NaN, inf or negative)")
        return depth

    def _labels(self, frame: CameraFrame, shape: tuple[int, int]) -> np.ndarray:
        try:
            sem = ma.image_to_labels(frame.semantic)
        except ma.AdapterError as exc:
            raise _RejectedError(_read_reason(exc, "bad_message"), f"semantic: {exc}") from exc
        if sem.shape != shape:
            raise _RejectedError(
                "size_mismatch", f"semantic is {sem.shape[1]}x{sem.shape[0]}, the image {shape[1]}x{shape[0]}"
            )
        if self.label_table is not None:
            sem = apply_label_map(sem, self.label_table)
        valid = _VALID_LABELS[sem]
        if not valid.all():
            bad = np.unique(sem[~valid])
            shown = ", ".join(map(str, bad[:8])) + (" ..." if bad.size > 8 else "")
            raise _RejectedError("bad_labels", f"semantic has ids outside the label set (0..11, 255): {shown}")
        return sem

    def _check_speed(self, frame: CameraFrame, T: np.ndarray, max_speed: float) -> None:
        prev = self._previous.get(frame.camera)
        if max_speed <= 0 or prev is None or frame.stamp_ns <= prev[0]:
            return
        dist = float(np.linalg.norm(T[:3, 3] - prev[1]))
        dt = (frame.stamp_ns - prev[0]) / NS_PER_S
        if dist > max_speed * dt:
            raise _RejectedError(
                "pose_jump",
                f"the pose moved {dist:.3f} m in {dt:.3f} s ({dist / dt:.3g} m/s > node.max_pose_speed {max_speed:g})",
            )

    def _enqueue_groups(self, groups: list[SyncedGroup]) -> None:
        for g in groups:
            built: list[tuple[CameraFrame, Observation]] = []
            t0 = time.perf_counter()
            for f in g.frames:
                at = f"{f.camera} at {f.stamp_ns / NS_PER_S:.6f} s"
                try:
                    built.append((f, self._build(f)))
                except _RejectedError as exc:
                    self._counters.drop(exc.reason, f"{at}: {exc}")
                except TransformError as exc:  # pose_source odom: no TF from the odometry's child to the camera
                    self._counters.drop("no_tf", f"{at}: {exc}")
                except GemOccError as exc:
                    self._counters.drop("bad_message", f"{at}: {exc}")
                except (ValueError, TypeError, AttributeError, IndexError, OverflowError, ArithmeticError) as exc:
                    # A message malformed in a way no check names: the frame goes, the input keeps running.
                    self._counters.drop("bad_message", f"{at}: {type(exc).__name__}: {exc}")
            if not built:
                continue
            self._counters.convert_ms.append(1e3 * (time.perf_counter() - t0))
            obs = [o for _, o in built]
            for f, o in built:
                self._previous[f.camera] = (f.stamp_ns, o.T_world_cam[:3, 3].copy())
            item: Observation | ObservationGroup = obs[0] if len(self.config.cameras) == 1 else ObservationGroup(obs)
            self.last_pose = obs[0].T_world_cam
            self.last_stamp_ns = g.stamp_ns
            self._counters.frames_synced += 1
            self._push(item)
