"""Pure functions between ROS 2 messages and numpy, for rclpy and rosbags messages alike.

Readers take any message object with the standard field names (rclpy generated classes or rosbags
dataclasses). Builders take ``msg_type``: None builds rclpy messages (imported lazily, so this package imports
without ROS 2), a message class or a rosbags ``Typestore`` builds rosbags messages. Every failure on bad input
is an ``AdapterError`` naming the field.
"""

from __future__ import annotations

from msg_adapters.camera_info import (
    DISTORTION_MODELS,
    CameraIntrinsics,
    camera_info_to_intrinsics,
    camera_info_to_K,
    make_camera_info,
)
from msg_adapters.compressed import (
    CompressedFormat,
    depth_to_compressed_depth,
    is_compressed,
    parse_format,
    rgb_to_compressed_image,
)
from msg_adapters.errors import AdapterError
from msg_adapters.image import (
    ENCODINGS,
    depth_to_image,
    image_to_depth,
    image_to_labels,
    image_to_ndarray,
    image_to_rgb,
    ndarray_to_image,
)
from msg_adapters.markers import graph_markers
from msg_adapters.occupancy_grid import occupancy_grid_msg, occupancy_grid_to_array
from msg_adapters.pointcloud import (
    DATATYPES,
    VOXEL_DTYPE,
    array_to_pointcloud2,
    label_rgb,
    pack_rgb,
    pointcloud2_dtype,
    pointcloud2_to_array,
    pointcloud2_to_voxels,
    pointcloud2_to_xyz,
    unpack_rgb,
    voxels_to_pointcloud2,
)
from msg_adapters.pose import (
    matrix_to_pose,
    matrix_to_pose_stamped,
    matrix_to_quaternion,
    matrix_to_transform,
    matrix_to_transform_stamped,
    odometry_to_matrix,
    pose_to_matrix,
    quaternion_to_matrix,
    transform_to_matrix,
)
from msg_adapters.time import make_header, ns_to_stamp, sec_to_stamp, stamp_to_ns, stamp_to_sec

__all__ = [
    "DATATYPES",
    "DISTORTION_MODELS",
    "ENCODINGS",
    "VOXEL_DTYPE",
    "AdapterError",
    "CameraIntrinsics",
    "CompressedFormat",
    "array_to_pointcloud2",
    "camera_info_to_K",
    "camera_info_to_intrinsics",
    "depth_to_compressed_depth",
    "depth_to_image",
    "graph_markers",
    "image_to_depth",
    "image_to_labels",
    "image_to_ndarray",
    "image_to_rgb",
    "is_compressed",
    "label_rgb",
    "make_camera_info",
    "make_header",
    "matrix_to_pose",
    "matrix_to_pose_stamped",
    "matrix_to_quaternion",
    "matrix_to_transform",
    "matrix_to_transform_stamped",
    "ndarray_to_image",
    "ns_to_stamp",
    "occupancy_grid_msg",
    "occupancy_grid_to_array",
    "odometry_to_matrix",
    "pack_rgb",
    "parse_format",
    "pointcloud2_dtype",
    "pointcloud2_to_array",
    "pointcloud2_to_voxels",
    "pointcloud2_to_xyz",
    "pose_to_matrix",
    "quaternion_to_matrix",
    "rgb_to_compressed_image",
    "sec_to_stamp",
    "stamp_to_ns",
    "stamp_to_sec",
    "transform_to_matrix",
    "unpack_rgb",
    "voxels_to_pointcloud2",
]
