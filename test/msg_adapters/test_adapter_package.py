"""Package-level properties of msg_adapters: exports, no ROS at import, one exception type."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import msg_adapters
from gem_occ_ros.errors import InputError
from msg_adapters import AdapterError

ROOT = Path(__file__).resolve().parents[2]

NO_ROS = """
import sys
for name in ("rclpy", "sensor_msgs", "geometry_msgs", "std_msgs", "builtin_interfaces", "rosidl_runtime_py"):
    sys.modules[name] = None  # any import of these now fails
import numpy as np
import msg_adapters as ma
from rosbags.typesys import Stores, get_typestore
ts = get_typestore(Stores.ROS2_JAZZY)
img = ma.ndarray_to_image(np.zeros((2, 2, 3), np.uint8), "rgb8", msg_type=ts)
assert ma.image_to_rgb(img).shape == (2, 2, 3)
cloud = ma.voxels_to_pointcloud2(np.zeros((1, 3)), np.ones(1, np.uint8), np.ones(1), msg_type=ts)
assert ma.pointcloud2_to_voxels(cloud)[1][0] == 1
try:
    ma.ndarray_to_image(np.zeros((2, 2), np.uint8), "mono8")
except ma.AdapterError as e:
    assert "msg_type" in str(e), e
else:
    raise SystemExit("expected AdapterError without rclpy")
print("ok")
"""


def test_imports_and_works_without_ros():
    out = subprocess.run([sys.executable, "-c", NO_ROS], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


def test_exports():
    assert sorted(msg_adapters.__all__) == sorted(set(msg_adapters.__all__))
    for name in msg_adapters.__all__:
        assert hasattr(msg_adapters, name), name


def test_error_type():
    assert issubclass(AdapterError, InputError) and issubclass(AdapterError, ValueError)
    e = AdapterError("Image.data", "too short")
    assert str(e) == "Image.data: too short" and e.field == "Image.data" and e.problem == "too short"


CHECKED = """
import numpy as np
import msg_adapters as ma
from rclpy.serialization import deserialize_message, serialize_message
img = ma.ndarray_to_image(np.zeros((4, 4, 3), np.uint8), "rgb8", stamp=1.0, frame_id="c")
assert ma.image_to_rgb(deserialize_message(serialize_message(img), type(img))).shape == (4, 4, 3)
ma.depth_to_image(np.ones((2, 2)), encoding="16UC1")
ma.make_camera_info(np.array([[1.0, 0, 1], [0, 1, 1], [0, 0, 1]]), 4, 4)
ma.matrix_to_pose_stamped(np.eye(4), frame_id="map")
ma.matrix_to_transform_stamped(np.eye(4), frame_id="map", child_frame_id="cam")
ma.voxels_to_pointcloud2(np.zeros((2, 3)), np.ones(2, np.uint8), np.ones(2))
print("ok")
"""


def test_builders_pass_rclpy_field_checks():
    # With ROS_PYTHON_CHECK_FIELDS=1 the generated setters assert every field's type; builders must satisfy them.
    env = {**os.environ, "ROS_PYTHON_CHECK_FIELDS": "1"}
    out = subprocess.run([sys.executable, "-c", CHECKED], cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr
