"""Build the input messages of ``gem_occ_node`` for one posed frame (tests, ``gem-occ bench node``).

:class:`~gem_occ_ros.data.box_room.BoxRoom` (exported here too) gives frames with analytic depth, labels and
ground truth, so that the node can be exercised end to end without the simulator.
"""

from __future__ import annotations

from typing import Any

import numpy as np

import msg_adapters as ma
from gem_occ_ros.data.box_room import BoxRoom
from gem_occ_ros.types import Observation

__all__ = ["BoxRoom", "frame_messages", "tf_message"]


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
