"""Ingest: camera streams and TF in, synchronized and converted observations out (no rclpy).

Messages are duck-typed (rclpy objects or rosbags-deserialized ones) and converted with ``msg_adapters``.
Every input method only synchronizes, converts and hands the frames on; the worker integrates them.

Colour and labels may be sensor_msgs/Image or CompressedImage, depth an Image or image_transport's
compressedDepth (``msg_adapters`` tells them apart). The pose of a frame is, by ``pose_source``: a PoseStamped
of the optical frame (topic); a nav_msgs/Odometry of a robot frame, composed with the TF from its
``child_frame_id`` to the image's frame (odom); or a TF lookup map -> image frame (tf).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeAlias

import numpy as np

import msg_adapters as ma
from gem_occ_ros.config import MapperConfig
from gem_occ_ros.errors import GemOccError, InputError
from gem_occ_ros.label_map import apply_label_map, load_label_map
from gem_occ_ros.pipeline.stats import Counters
from gem_occ_ros.sync import CameraFrame, StampSynchronizer, SyncedGroup
from gem_occ_ros.tf_buffer import TransformBuffer, TransformError
from gem_occ_ros.types import Observation, ObservationGroup
from gem_occ_ros.units import NS_PER_S

__all__ = ["Ingest", "RosMessage"]

RosMessage: TypeAlias = Any
"""A ROS message of either flavour (rclpy or rosbags); neither ships type stubs, ``msg_adapters`` checks them."""


class Ingest:
    """Synchronizes the camera streams (and TF), converts each synchronized frame and hands it to ``push``.

    Args:
        config: The whole configuration (cameras, pose_source, map_frame and the ``node`` section are used).
        tf: The TF buffer to fill from /tf and /tf_static (and to look camera poses up in).
        counters: Counted into under ``counters.lock``, which every method holds while it works.
        push: Receives each frame (an Observation, or an ObservationGroup with several cameras); called with
            ``counters.lock`` held.
        now: Wall-clock time (s) for the synchronizer's timeouts, or None for message time only.
    """

    def __init__(
        self,
        config: MapperConfig,
        *,
        tf: TransformBuffer,
        counters: Counters,
        push: Callable[[Observation | ObservationGroup], None],
        now: Callable[[], float | None],
    ) -> None:
        self.config = config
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
        )
        self.last_pose: np.ndarray | None = None
        """T_map_cam of the newest synchronized frame (centre of the local publish scope)."""
        self.last_stamp_ns = 0
        self.label_table: np.ndarray | None = load_label_map(nc.label_map) if nc.label_map else None
        """The (256,) lookup of ``node.label_map`` applied to every semantic image, or None (labels as given)."""

    def add(self, camera: str, stream: str, msg: RosMessage) -> None:
        """A message of ``stream`` (one of :data:`gem_occ_ros.sync.STREAMS`) of ``camera``."""
        if camera not in self.sync.cameras:
            raise InputError(f"camera {camera!r} is not in cameras {self.sync.cameras}")
        c = self._counters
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
            groups = self.sync.add(camera, stream, msg, stamp, frame_id=frame_id, now=self._now())
            self._enqueue_groups(groups)

    def on_tf(self, msg: RosMessage, *, static: bool = False) -> None:
        """A tf2_msgs/TFMessage from /tf (``static=False``) or /tf_static (``static=True``)."""
        key = "tf_static" if static else "tf"
        c = self._counters
        newest = None
        with c.lock:
            c.received[key] += 1
            for tr in getattr(msg, "transforms", ()):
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
                except (GemOccError, AttributeError, TypeError) as exc:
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
        nc = self.config.node
        rgb = ma.image_to_rgb(frame.image)
        K = ma.camera_info_to_K(frame.camera_info)
        if self.config.pose_source == "tf":
            T = frame.pose
        elif self.config.pose_source == "odom":
            T = self._odom_pose(frame)
        else:
            self._check_map_frame(frame.pose, "pose")
            T = ma.pose_to_matrix(frame.pose)
        depth = ma.image_to_depth(frame.depth, depth_scale=nc.depth_scale) if frame.depth is not None else None
        sem = ma.image_to_labels(frame.semantic) if frame.semantic is not None else None
        if sem is not None and self.label_table is not None:
            sem = apply_label_map(sem, self.label_table)
        obs = Observation(
            stamp=frame.stamp_ns / NS_PER_S,
            rgb=rgb,
            K=K,
            T_world_cam=T,
            depth=depth,
            semantic=sem,
            camera=frame.camera,
        )
        return obs.validate()

    def _enqueue_groups(self, groups: list[SyncedGroup]) -> None:
        for g in groups:
            obs: list[Observation] = []
            for f in g.frames:
                try:
                    obs.append(self._build(f))
                except TransformError as exc:  # pose_source odom: no TF from the odometry's child to the camera
                    self._counters.drop("no_tf", f"{f.camera} at {f.stamp_ns / NS_PER_S:.6f} s: {exc}")
                except GemOccError as exc:
                    self._counters.drop("bad_message", f"{f.camera} at {f.stamp_ns / NS_PER_S:.6f} s: {exc}")
            if not obs:
                continue
            item: Observation | ObservationGroup = obs[0] if len(self.config.cameras) == 1 else ObservationGroup(obs)
            self.last_pose = obs[0].T_world_cam
            self.last_stamp_ns = g.stamp_ns
            self._counters.frames_synced += 1
            self._push(item)
