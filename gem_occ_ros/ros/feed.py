"""Build and publish the input messages of ``gem_occ_node`` for one posed frame (tests, ``gem-occ bench node``).

A small box-room scene with analytic depth, labels and ground truth is included, so that the node can be
exercised end to end without the simulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

import msg_adapters as ma
from gem_occ_ros.labels import STATE_FREE, STATE_OCCUPIED, STATE_UNKNOWN, label_colors
from gem_occ_ros.types import Observation

__all__ = ["BoxRoom", "frame_messages", "tf_message"]

CEILING, FLOOR, WALL, FURNITURE = 1, 2, 3, 10


def look_at_pose(position: np.ndarray, yaw: float, pitch_down: float = 0.25) -> np.ndarray:
    """T_world_cam of an optical frame (x right, y down, z forward) looking along ``yaw``, tilted down."""
    cp, sp = math.cos(pitch_down), math.sin(pitch_down)
    z = np.array([cp * math.cos(yaw), cp * math.sin(yaw), -sp])
    x = np.array([math.sin(yaw), -math.cos(yaw), 0.0])
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, position
    return T


@dataclass
class BoxRoom:
    """An axis-aligned room [0, size] with one furniture block; rays are cast analytically.

    Attributes:
        size: Room extent (m) along x, y, z.
        block_min / block_max: Corners of the furniture block.
        width / height: Image size (px); the camera has a 60 deg horizontal field of view.
    """

    size: tuple[float, float, float] = (5.0, 4.0, 2.6)
    block_min: tuple[float, float, float] = (3.4, 0.6, 0.0)
    block_max: tuple[float, float, float] = (4.4, 1.6, 0.8)
    width: int = 320
    height: int = 240

    @property
    def K(self) -> np.ndarray:
        f = 0.5 * self.width / math.tan(math.radians(30.0))
        return np.array([[f, 0, (self.width - 1) / 2], [0, f, (self.height - 1) / 2], [0, 0, 1.0]])

    def pose(self, i: int, n: int) -> np.ndarray:
        """Camera ``i`` of ``n`` on a small circle around the room centre, turning a full circle."""
        a = 2 * math.pi * i / max(n, 1)
        c = np.array(self.size) / 2
        pos = np.array([c[0] - 0.6 + 0.3 * math.cos(a), c[1] + 0.3 * math.sin(a), 1.3])
        return look_at_pose(pos, a)

    def render(self, T: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rgb (H, W, 3) uint8, depth (H, W) float32 m, labels (H, W) uint8) seen from T_world_cam."""
        h, w = self.height, self.width
        K = self.K
        u, v = np.meshgrid(np.arange(w), np.arange(h))
        d_cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, float)], -1)
        d = d_cam.reshape(-1, 3) @ T[:3, :3].T  # z_cam = 1: the ray parameter t is the depth
        o = T[:3, 3]
        hi = np.array(self.size)
        with np.errstate(divide="ignore", invalid="ignore"):
            t_axes = np.where(d > 0, (hi - o) / d, np.where(d < 0, (0.0 - o) / d, np.inf))
        axis = np.argmin(t_axes, axis=1)
        t = t_axes[np.arange(len(d)), axis]
        hit_z = o[2] + t * d[:, 2]
        labels = np.where(axis < 2, WALL, np.where(hit_z > hi[2] / 2, CEILING, FLOOR)).astype(np.uint8)
        # The block (slab test), seen from outside.
        bmin, bmax = np.array(self.block_min), np.array(self.block_max)
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (bmin - o) / d, (bmax - o) / d
        tn = np.nanmax(np.minimum(t1, t2), axis=1)
        tf = np.nanmin(np.maximum(t1, t2), axis=1)
        hit_block = (tn <= tf) & (tn > 0) & (tn < t)
        t = np.where(hit_block, tn, t)
        labels[hit_block] = FURNITURE
        depth = t.reshape(h, w).astype(np.float32)
        labels = labels.reshape(h, w)
        shade = (0.75 + 0.25 * np.sin(0.05 * u + 0.07 * v))[..., None]
        rgb = np.clip(label_colors(labels) * shade, 0, 255).astype(np.uint8)
        return rgb, depth, labels

    def observation(self, i: int, n: int, *, stamp: float | None = None) -> Observation:
        """Frame ``i`` of ``n`` as an Observation (stamp ``i / 15`` s unless given)."""
        T = self.pose(i, n)
        rgb, depth, labels = self.render(T)
        t = i / 15.0 if stamp is None else stamp
        return Observation(stamp=t, rgb=rgb, K=self.K, T_world_cam=T, depth=depth, semantic=labels)

    def ground_truth(self, points: np.ndarray, *, margin: float = 0.06) -> tuple[np.ndarray, np.ndarray]:
        """Expected (state, label) at points: OCCUPIED within ``margin`` of a surface, FREE inside, else UNKNOWN.

        Only meaningful for points the camera saw; callers pick such points.
        """
        p = np.asarray(points, float)
        hi = np.array(self.size)
        bmin, bmax = np.array(self.block_min), np.array(self.block_max)
        inside = np.all((p > margin) & (p < hi - margin), axis=1)
        d_wall = np.minimum(p, hi - p)
        near = np.all((p > -margin) & (p < hi + margin), axis=1) & (d_wall.min(axis=1) < margin)
        in_block = np.all((p > bmin - margin) & (p < bmax + margin), axis=1)
        state = np.full(len(p), STATE_UNKNOWN, np.uint8)
        state[inside] = STATE_FREE
        state[near | in_block] = STATE_OCCUPIED
        label = np.zeros(len(p), np.uint8)
        axis = np.argmin(d_wall, axis=1)
        wall_label = np.where(axis < 2, WALL, np.where(p[:, 2] > hi[2] / 2, CEILING, FLOOR))
        label[near] = wall_label[near]
        label[in_block] = FURNITURE
        return state, label


def frame_messages(
    obs: Observation,
    *,
    frame_id: str = "camera_optical",
    map_frame: str = "map",
    depth_encoding: str = "32FC1",
    semantic: bool = True,
    msg_type: Any = None,
) -> dict[str, Any]:
    """The node's input messages of one observation: image, camera_info, pose, depth, semantic (rclpy by default)."""
    h, w = obs.shape
    stamp = ma.sec_to_stamp(obs.stamp) if msg_type is None else obs.stamp
    out = {
        "image": ma.ndarray_to_image(obs.rgb, "rgb8", stamp=stamp, frame_id=frame_id, msg_type=msg_type),
        "camera_info": ma.make_camera_info(obs.K, w, h, stamp=stamp, frame_id=frame_id, msg_type=msg_type),
        "pose": ma.matrix_to_pose_stamped(obs.T_world_cam, stamp=stamp, frame_id=map_frame, msg_type=msg_type),
    }
    if obs.depth is not None:
        out["depth"] = ma.depth_to_image(
            obs.depth, encoding=depth_encoding, stamp=stamp, frame_id=frame_id, msg_type=msg_type
        )
    if semantic and obs.semantic is not None:
        out["semantic"] = ma.ndarray_to_image(obs.semantic, "mono8", stamp=stamp, frame_id=frame_id, msg_type=msg_type)
    return out


def tf_message(transforms: list[tuple[str, str, float, np.ndarray]]) -> Any:
    """An rclpy tf2_msgs/TFMessage from (parent, child, stamp s, T_parent_child) tuples."""
    from tf2_msgs.msg import TFMessage

    msg = TFMessage()
    msg.transforms = [
        ma.matrix_to_transform_stamped(T, stamp=t, frame_id=parent, child_frame_id=child)
        for parent, child, t, T in transforms
    ]
    return msg
