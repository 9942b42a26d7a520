"""Observations -> the ROS messages ``gem_occ_node`` subscribes to (rosbags flavour), topic by topic.

Per camera namespace ``<cam>``: ``/<cam>/camera_info``, ``/<cam>/pose`` (PoseStamped in the map frame),
``/<cam>/depth``, ``/<cam>/semantic`` and ``/<cam>/image`` (rgb8), all stamped with the observation's stamp,
plus ``/tf`` (map -> ``base_link``) and once ``/tf_static`` (``base_link`` -> each camera's optical frame).
``base_link`` is the first camera's optical frame turned to the ROS body convention (x forward, z up); the
other cameras of a pano group hang off it rigidly, as on a real rig.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from rosbags.typesys.store import Typestore

import msg_adapters as ma
from gem_occ_ros.errors import DataError, InputError
from gem_occ_ros.types import Observation, ObservationGroup

__all__ = [
    "R_BASE_OPTICAL",
    "CameraTopics",
    "MessageFactory",
    "StampedMessage",
    "TopicTemplates",
    "as_group",
    "stamp_ns",
]

R_BASE_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
"""Rotation base (x forward, y left, z up) <- optical (x right, y down, z forward), as in REP 103."""

_RIGID_TOL = 1e-4  # metres / radians-ish (max abs difference of the 4x4) for "the rig did not move"


class StampedMessage(NamedTuple):
    """A message with its topic, type and bag timestamp (ns)."""

    topic: str
    msgtype: str
    timestamp: int
    msg: Any


@dataclass(frozen=True)
class TopicTemplates:
    """Topic and frame names per camera; ``{camera}`` is the namespace, ``{camera_id}`` it with '/' -> '_'."""

    image: str = "{camera}/image"
    camera_info: str = "{camera}/camera_info"
    depth: str = "{camera}/depth"
    semantic: str = "{camera}/semantic"
    pose: str = "{camera}/pose"
    frame_id: str = "{camera_id}_optical_frame"


def _absolute(topic: str) -> str:
    return topic if topic.startswith("/") else f"/{topic}"


@dataclass(frozen=True)
class CameraTopics:
    """Resolved (absolute) topic names and the optical frame of one camera namespace."""

    camera: str
    image: str
    camera_info: str
    depth: str
    semantic: str
    pose: str
    frame_id: str

    @classmethod
    def for_camera(cls, camera: str, templates: TopicTemplates | None = None) -> CameraTopics:
        """Names of ``camera`` (a namespace such as ``camera`` or ``pano/cam0``) from ``templates``."""
        t = templates or TopicTemplates()
        ns = camera.strip("/")
        fmt = {"camera": ns, "camera_id": ns.replace("/", "_")}
        return cls(
            camera=camera,
            image=_absolute(t.image.format(**fmt)),
            camera_info=_absolute(t.camera_info.format(**fmt)),
            depth=_absolute(t.depth.format(**fmt)),
            semantic=_absolute(t.semantic.format(**fmt)),
            pose=_absolute(t.pose.format(**fmt)),
            frame_id=t.frame_id.format(**fmt),
        )


@functools.cache
def _time_cls() -> type:
    from gem_occ_ros.bag.typestore import jazzy_typestore

    return jazzy_typestore().types["builtin_interfaces/msg/Time"]


def _stamp(seconds: float) -> Any:
    return ma.sec_to_stamp(seconds, _time_cls())


def stamp_ns(seconds: float) -> int:
    """Seconds -> integer nanoseconds, rounded once (as ``msg_adapters.sec_to_stamp``)."""
    return ma.stamp_to_ns(_stamp(seconds))


def as_group(item: Observation | ObservationGroup | Sequence[Observation]) -> list[Observation]:
    """The observations of one time step as a list."""
    if isinstance(item, Observation):
        return [item]
    return list(item)


class MessageFactory:
    """Builds the input messages of ``gem_occ_node`` for observation groups, in publishing order.

    Args:
        typestore: rosbags typestore whose classes are built.
        templates: Topic / frame naming.
        map_frame: Frame of poses and of ``/tf`` parents.
        base_frame: Robot frame carrying the camera(s).
        depth_encoding: ``32FC1`` (metres) or ``16UC1`` (millimetres).
        tf: Also produce ``/tf`` and ``/tf_static``.
    """

    def __init__(
        self,
        typestore: Typestore,
        *,
        templates: TopicTemplates | None = None,
        map_frame: str = "map",
        base_frame: str = "base_link",
        depth_encoding: str = "32FC1",
        tf: bool = True,
    ) -> None:
        if depth_encoding not in ("32FC1", "16UC1"):
            raise DataError(f"depth encoding: {depth_encoding!r} is not 32FC1 or 16UC1")
        self.typestore = typestore
        self.templates = templates or TopicTemplates()
        self.map_frame = map_frame
        self.base_frame = base_frame
        self.depth_encoding = depth_encoding
        self.tf = tf
        self.cameras: dict[str, CameraTopics] = {}
        self._rig: dict[str, np.ndarray] | None = None  # T_base_optical per camera
        self._first: str | None = None

    def topics(self, camera: str) -> CameraTopics:
        """Names for ``camera`` (cached)."""
        if camera not in self.cameras:
            self.cameras[camera] = CameraTopics.for_camera(camera, self.templates)
        return self.cameras[camera]

    def _T_world_base(self, obs: list[Observation]) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = R_BASE_OPTICAL.T  # optical <- base
        return np.asarray(obs[0].T_world_cam, dtype=np.float64) @ T

    def _check_rig(self, obs: list[Observation]) -> np.ndarray:
        T_wb = self._T_world_base(obs)
        names = [o.camera for o in obs]
        if self._rig is None:
            self._first = names[0]
            inv = np.linalg.inv(T_wb)
            self._rig = {o.camera: inv @ np.asarray(o.T_world_cam, dtype=np.float64) for o in obs}
            return T_wb
        if names[0] != self._first or set(names) - self._rig.keys():
            raise DataError(f"t={obs[0].stamp}: cameras {names} differ from the first group's {sorted(self._rig)}")
        inv = np.linalg.inv(T_wb)
        for o in obs[1:]:
            dev = np.abs(inv @ np.asarray(o.T_world_cam, dtype=np.float64) - self._rig[o.camera]).max()
            if dev > _RIGID_TOL:
                raise DataError(
                    f"t={o.stamp}: camera {o.camera} moved by {dev:.3g} relative to {names[0]}; "
                    "its transform cannot be static (write the bag with tf disabled and use pose topics)"
                )
        return T_wb

    def static_transforms(self) -> StampedMessage | None:
        """``/tf_static`` for the rig seen in the first group (None before it or without tf)."""
        if not self.tf or self._rig is None:
            return None
        ts = self.typestore
        stamp0 = self._stamp0
        transforms = [
            ma.matrix_to_transform_stamped(
                T, stamp=stamp0, frame_id=self.base_frame, child_frame_id=self.topics(cam).frame_id, msg_type=ts
            )
            for cam, T in self._rig.items()
        ]
        msg = ts.types["tf2_msgs/msg/TFMessage"](transforms=transforms)
        return StampedMessage("/tf_static", "tf2_msgs/msg/TFMessage", ma.stamp_to_ns(stamp0), msg)

    def group_messages(self, item: Observation | ObservationGroup | Sequence[Observation]) -> list[StampedMessage]:
        """Messages of one time step: (``/tf_static`` the first time), ``/tf``, then per camera
        camera_info, pose, depth, semantic and image last."""
        obs = as_group(item)
        if not obs:
            return []
        ts = self.typestore
        stamp = _stamp(obs[0].stamp)
        t_ns = ma.stamp_to_ns(stamp)
        out: list[StampedMessage] = []
        try:
            if self.tf:
                first = self._rig is None
                T_wb = self._check_rig(obs)
                if first:
                    self._stamp0 = stamp
                    static = self.static_transforms()
                    assert static is not None
                    out.append(static)
                tf = ma.matrix_to_transform_stamped(
                    T_wb, stamp=stamp, frame_id=self.map_frame, child_frame_id=self.base_frame, msg_type=ts
                )
                out.append(
                    StampedMessage(
                        "/tf", "tf2_msgs/msg/TFMessage", t_ns, ts.types["tf2_msgs/msg/TFMessage"](transforms=[tf])
                    )
                )
            for o in obs:
                out.extend(self._camera_messages(o, stamp, t_ns))
        except (ma.AdapterError, InputError) as exc:
            raise DataError(f"t={obs[0].stamp}: {exc}") from exc
        return out

    def _camera_messages(self, o: Observation, stamp: Any, t_ns: int) -> Iterable[StampedMessage]:
        ts, names = self.typestore, self.topics(o.camera)
        frame = names.frame_id
        h, w = o.rgb.shape[:2]
        yield StampedMessage(
            names.camera_info,
            "sensor_msgs/msg/CameraInfo",
            t_ns,
            ma.make_camera_info(o.K, w, h, stamp=stamp, frame_id=frame, msg_type=ts),
        )
        yield StampedMessage(
            names.pose,
            "geometry_msgs/msg/PoseStamped",
            t_ns,
            ma.matrix_to_pose_stamped(o.T_world_cam, stamp=stamp, frame_id=self.map_frame, msg_type=ts),
        )
        if o.depth is not None:
            depth = ma.depth_to_image(o.depth, encoding=self.depth_encoding, stamp=stamp, frame_id=frame, msg_type=ts)
            yield StampedMessage(names.depth, "sensor_msgs/msg/Image", t_ns, depth)
        if o.semantic is not None:
            sem = ma.ndarray_to_image(o.semantic, "mono8", stamp=stamp, frame_id=frame, msg_type=ts)
            yield StampedMessage(names.semantic, "sensor_msgs/msg/Image", t_ns, sem)
        rgb = ma.ndarray_to_image(o.rgb, "rgb8", stamp=stamp, frame_id=frame, msg_type=ts)
        yield StampedMessage(names.image, "sensor_msgs/msg/Image", t_ns, rgb)
