"""``gem-occ play`` in a real second process: stamps as recorded, /clock, /tf_static latched for late subscribers."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
import rclpy
from bag_synth import make_frames
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image
from tf2_msgs.msg import TFMessage

from gem_occ_ros.bag.convert import write_observations
from gem_occ_ros.bag.play import message_class
from gem_occ_ros.errors import DataError

N = 15  # 10 Hz: 1.4 s of bag time


def test_message_class():
    assert message_class("sensor_msgs/msg/Image") is Image
    with pytest.raises(DataError, match="no such message type"):
        message_class("test_msgs/msg/BasicTypes")


@pytest.mark.ros
def test_play_into_live_graph(tmp_path, ros_env, rclpy_context):
    frames = list(make_frames(N))
    write_observations(frames, tmp_path / "bag", storage="sqlite3")
    node = rclpy.create_node("gem_occ_test_play_sub", context=rclpy_context)
    executor = rclpy.executors.SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    images: list[Image] = []
    clocks: list[Clock] = []
    static: list[TFMessage] = []
    reliable = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(Image, "/camera/image", images.append, reliable)
    node.create_subscription(Clock, "/clock", clocks.append, 100)
    cmd = [sys.executable, "-m", "gem_occ_ros.cli", "play", str(tmp_path / "bag"), "--wait-for", "/camera/image"]
    proc = subprocess.Popen(cmd, env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30
        while not images and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert images, "no image from the player"
        # Subscribed after /tf_static was published: transient-local durability still delivers it.
        latched = QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
        )
        node.create_subscription(TFMessage, "/tf_static", static.append, latched)
        while proc.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        for _ in range(20):
            executor.spin_once(timeout_sec=0.02)
        out, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        executor.shutdown()
        node.destroy_node()
    assert proc.returncode == 0, err
    assert f"played {1 + N * 6} messages" in out
    assert "[play]" in err  # the progress line
    assert len(images) == N
    stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in images]
    assert stamps == pytest.approx([o.stamp for o in frames], abs=1e-9)
    assert bytes(images[3].data) == frames[3].rgb.tobytes()
    assert clocks and 100.0 <= clocks[-1].clock.sec + clocks[-1].clock.nanosec * 1e-9 <= 100.0 + 0.1 * N
    assert len(static) == 1 and static[0].transforms[0].child_frame_id == "camera_optical_frame"


@pytest.mark.ros
def test_play_skips_what_cannot_be_published(realdata, ros_env):
    bag = realdata / "rerun_rosbag2_humble_mcap/crates/store/re_data_loader/tests/assets"
    cmd = [sys.executable, "-m", "gem_occ_ros.cli", "play", str(bag), "--rate", "0", "--quiet"]
    proc = subprocess.run(cmd, env=ros_env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "skipping topic /range: the bag's sensor_msgs/msg/Range differs" in proc.stderr
    assert "played " in proc.stdout
