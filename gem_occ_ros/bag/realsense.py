"""Posed RGB-D frames -> a rosbag2 laid out as a RealSense camera on a robot records it.

Topics (``realsense2_camera`` names with ``align_depth`` on, colour through image_transport's ``compressed``
plugin, the pose only in the robot's TF tree):

- ``/camera/color/image_raw/compressed``: sensor_msgs/CompressedImage, the frame's own encoded bytes (JPEG or
  PNG) with the format string compressed_image_transport writes for an ``rgb8`` camera
  (``rgb8; jpeg compressed bgr8``).
- ``/camera/aligned_depth_to_color/image_raw``: sensor_msgs/Image 16UC1 millimetres (REP 118), 0 invalid.
- ``/camera/color/camera_info``: sensor_msgs/CameraInfo.
- ``/tf``: ``world -> base_link`` per frame; ``/tf_static``: ``base_link -> camera_color_optical_frame`` once.

There is no pose topic: ``T_world_camera = T_world_base @ T_base_optical`` is all a reader gets.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np
from rosbags.interfaces import Qos

import msg_adapters as ma
from gem_occ_ros.bag.convert import BagSummary
from gem_occ_ros.bag.frames import R_BASE_OPTICAL
from gem_occ_ros.bag.writer import BagWriter, qos_profile
from gem_occ_ros.data.rgbd import read_7scenes_files
from gem_occ_ros.errors import DataError
from gem_occ_ros.types import Observation

__all__ = [
    "BASE_FRAME",
    "CAMERA_INFO_TOPIC",
    "COLOR_TOPIC",
    "DEPTH_TOPIC",
    "MAP_FRAME",
    "OPTICAL_FRAME",
    "T_BASE_OPTICAL",
    "EncodedFrame",
    "compressed_format",
    "seven_scenes_frames",
    "seven_scenes_to_realsense",
    "write_realsense_bag",
]

COLOR_TOPIC = "/camera/color/image_raw/compressed"
DEPTH_TOPIC = "/camera/aligned_depth_to_color/image_raw"
CAMERA_INFO_TOPIC = "/camera/color/camera_info"
OPTICAL_FRAME = "camera_color_optical_frame"
BASE_FRAME = "base_link"
MAP_FRAME = "world"

T_BASE_OPTICAL = np.eye(4)
"""The camera on the robot: 0.2 m forward, 1.0 m up, looking along the robot's x axis (REP 103 optical axes)."""
T_BASE_OPTICAL[:3, :3] = R_BASE_OPTICAL
T_BASE_OPTICAL[:3, 3] = (0.2, 0.0, 1.0)
T_BASE_OPTICAL.setflags(write=False)

_MAGIC = {b"\xff\xd8\xff": "jpeg", b"\x89PNG\r\n\x1a\n": "png"}


class EncodedFrame(NamedTuple):
    """An observation with the encoded colour image it was decoded from."""

    obs: Observation
    color: bytes


def compressed_format(data: bytes) -> str:
    """The CompressedImage format compressed_image_transport writes for these bytes of an rgb8 camera.

    Raises:
        DataError: the bytes are neither JPEG nor PNG.
    """
    for magic, kind in _MAGIC.items():
        if data.startswith(magic):
            return f"rgb8; {kind} compressed bgr8"
    raise DataError(f"colour image: not JPEG or PNG (starts with {data[:8]!r})")


def _qos(topic: str) -> Qos:
    static = topic == "/tf_static"
    return qos_profile(transient_local=static, depth=1 if static else 10)


class _Builder:
    """The messages of one frame, for one typestore."""

    def __init__(self, bag: BagWriter, *, map_frame: str, T_base_optical: np.ndarray) -> None:
        self.bag = bag
        self.ts = bag.typestore
        self.map_frame = map_frame
        self.T_base_optical = np.asarray(T_base_optical, dtype=np.float64)
        self.T_optical_base = np.linalg.inv(self.T_base_optical)
        self.static_written = False

    def _write(self, topic: str, msgtype: str, t_ns: int, msg: Any) -> None:
        if topic not in self.bag.counts:
            self.bag.add_topic(topic, msgtype, qos=_qos(topic))
        self.bag.write(topic, t_ns, msg, msgtype=msgtype)

    def _tf(self, topic: str, T: np.ndarray, stamp: Any, parent: str, child: str) -> None:
        tf = ma.matrix_to_transform_stamped(T, stamp=stamp, frame_id=parent, child_frame_id=child, msg_type=self.ts)
        msg = self.ts.types["tf2_msgs/msg/TFMessage"](transforms=[tf])
        self._write(topic, "tf2_msgs/msg/TFMessage", ma.stamp_to_ns(stamp), msg)

    def frame(self, frame: EncodedFrame) -> None:
        o, ts = frame.obs, self.ts
        stamp = ma.sec_to_stamp(o.stamp, ts)
        t_ns = ma.stamp_to_ns(stamp)
        if not self.static_written:
            self._tf("/tf_static", self.T_base_optical, stamp, BASE_FRAME, OPTICAL_FRAME)
            self.static_written = True
        T_world_base = np.asarray(o.T_world_cam, dtype=np.float64) @ self.T_optical_base
        self._tf("/tf", T_world_base, stamp, self.map_frame, BASE_FRAME)
        h, w = o.rgb.shape[:2]
        info = ma.make_camera_info(o.K, w, h, stamp=stamp, frame_id=OPTICAL_FRAME, msg_type=ts)
        self._write(CAMERA_INFO_TOPIC, "sensor_msgs/msg/CameraInfo", t_ns, info)
        if o.depth is not None:
            # depth_to_image's default scale is REP 118's millimetres
            depth = ma.depth_to_image(o.depth, encoding="16UC1", stamp=stamp, frame_id=OPTICAL_FRAME, msg_type=ts)
            self._write(DEPTH_TOPIC, "sensor_msgs/msg/Image", t_ns, depth)
        header = ma.make_header(stamp=stamp, frame_id=OPTICAL_FRAME, msg_type=ts)
        image = ts.types["sensor_msgs/msg/CompressedImage"](
            header=header, format=compressed_format(frame.color), data=np.frombuffer(frame.color, dtype=np.uint8)
        )
        self._write(COLOR_TOPIC, "sensor_msgs/msg/CompressedImage", t_ns, image)


def write_realsense_bag(
    frames: Iterable[EncodedFrame],
    out: str | Path,
    *,
    storage: Literal["mcap", "sqlite3"] = "mcap",
    map_frame: str = MAP_FRAME,
    T_base_optical: np.ndarray = T_BASE_OPTICAL,
) -> BagSummary:
    """Write frames in time order as a RealSense-style bag (see the module docstring).

    Args:
        frames: Observations (pose = camera optical frame in ``map_frame``) with their encoded colour bytes.
        out: Bag folder to create (must not exist).
        storage: ``mcap`` or ``sqlite3``.
        map_frame: Root of ``/tf``.
        T_base_optical: Camera optical frame in ``base_link`` (``/tf_static``).

    Raises:
        DataError: the bag exists, a colour image is not JPEG / PNG, or a frame does not convert.
    """
    summary = BagSummary(Path(out), storage)
    with BagWriter(out, storage=storage) as bag:
        builder = _Builder(bag, map_frame=map_frame, T_base_optical=T_base_optical)
        for frame in frames:
            try:
                builder.frame(frame)
            except ma.AdapterError as exc:
                raise DataError(f"t={frame.obs.stamp}: {exc}") from exc
            summary.frames += 1
        summary.counts = dict(bag.counts)
    if summary.frames == 0:
        raise DataError(f"{out}: no frames to write")
    summary.bytes = sum(f.stat().st_size for f in summary.path.iterdir() if f.is_file())
    return summary


def seven_scenes_frames(src: str | Path, *, stride: int = 1, limit: int | None = None) -> Iterator[EncodedFrame]:
    """The frames of :func:`~gem_occ_ros.data.rgbd.read_7scenes` with their colour files' bytes."""
    for obs, color in read_7scenes_files(src, stride=stride, limit=limit):
        try:
            data = color.read_bytes()
        except OSError as exc:
            raise DataError(f"{color}: cannot read ({exc})") from exc
        yield EncodedFrame(obs, data)


def seven_scenes_to_realsense(
    src: str | Path,
    out: str | Path,
    *,
    stride: int = 1,
    limit: int | None = None,
    storage: Literal["mcap", "sqlite3"] = "mcap",
    map_frame: str = MAP_FRAME,
) -> BagSummary:
    """A 7-Scenes / 3DMatch folder -> a RealSense-style bag (every ``stride``-th frame, at most ``limit``)."""
    return write_realsense_bag(
        seven_scenes_frames(src, stride=stride, limit=limit), out, storage=storage, map_frame=map_frame
    )
