"""Two real ROS 2 processes exchange a gem_occ_interfaces service call and a PointCloud2 (no mocks)."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import Point
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2

from gem_occ_interfaces.srv import QueryOccupancy

pytestmark = pytest.mark.ros
PEER = Path(__file__).with_name("dds_peer.py")
N_POINTS = 100_000  # a 1.2 MB cloud: exercises the shared-memory transport of the profile


@pytest.fixture
def peer(ros_env, python_exe):
    proc = subprocess.Popen(
        [python_exe, str(PEER), str(N_POINTS)], env=ros_env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout.readline().strip() == "READY"
        yield proc
    finally:
        proc.stdin.close()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def test_service_and_cloud_between_processes(peer, rclpy_context):
    node = rclpy.create_node("gem_occ_test_client", context=rclpy_context)
    executor = rclpy.executors.SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    try:
        client = node.create_client(QueryOccupancy, "test_query")
        assert client.wait_for_service(timeout_sec=20.0), "service of the peer process never appeared"
        req = QueryOccupancy.Request()
        req.points = [Point(x=0.0, y=0.0, z=z) for z in (-1.0, 0.5, 2.0)]
        future = client.call_async(req)
        executor.spin_until_future_complete(future, timeout_sec=20.0)
        res = future.result()
        assert res is not None and res.success
        assert list(res.state) == [
            QueryOccupancy.Response.FREE,
            QueryOccupancy.Response.OCCUPIED,
            QueryOccupancy.Response.OCCUPIED,
        ]

        clouds: list[PointCloud2] = []
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        node.create_subscription(PointCloud2, "test_cloud", clouds.append, qos)
        deadline = time.monotonic() + 20.0
        while not clouds and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        assert clouds, "no PointCloud2 arrived from the peer process"
        cloud = clouds[0]
        assert cloud.width == N_POINTS and cloud.point_step == 12
        xyz = np.frombuffer(bytes(cloud.data), dtype=np.float32)
        np.testing.assert_array_equal(xyz, np.arange(3 * N_POINTS, dtype=np.float32))
    finally:
        executor.shutdown()
        node.destroy_node()
