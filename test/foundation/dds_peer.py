"""A second ROS 2 process for the foundation test: serves QueryOccupancy and publishes PointCloud2.

Run as ``python dds_peer.py N_POINTS``; prints READY when its service is up and exits after SECONDS
or when stdin closes. It answers each query point with OCCUPIED where z > 0, else FREE.
"""

from __future__ import annotations

import sys
import threading

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2, PointField

from gem_occ_interfaces.srv import QueryOccupancy


def make_cloud(n: int) -> PointCloud2:
    msg = PointCloud2()
    msg.header.frame_id = "map"
    msg.height, msg.width = 1, n
    msg.fields = [PointField(name=c, offset=4 * i, datatype=PointField.FLOAT32, count=1) for i, c in enumerate("xyz")]
    msg.point_step, msg.row_step = 12, 12 * n
    msg.is_dense = True
    msg.data = np.arange(3 * n, dtype=np.float32).tobytes()
    return msg


class Peer(Node):
    def __init__(self, n: int) -> None:
        super().__init__("gem_occ_test_peer")
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.pub = self.create_publisher(PointCloud2, "test_cloud", qos)
        self.srv = self.create_service(QueryOccupancy, "test_query", self.on_query)
        self.cloud = make_cloud(n)
        self.create_timer(0.2, lambda: self.pub.publish(self.cloud))

    def on_query(self, req: QueryOccupancy.Request, res: QueryOccupancy.Response) -> QueryOccupancy.Response:
        z = np.array([p.z for p in req.points], dtype=np.float32)
        occupied, free = QueryOccupancy.Response.OCCUPIED, QueryOccupancy.Response.FREE
        res.state = np.where(z > 0, occupied, free).astype(np.uint8).tolist()
        res.success = True
        res.message = f"{len(z)} points"
        return res


def main() -> None:
    rclpy.init()
    node = Peer(int(sys.argv[1]))
    # Exit when the test closes our stdin, so no process outlives its test.
    threading.Thread(target=lambda: (sys.stdin.read(), rclpy.try_shutdown()), daemon=True).start()
    print("READY", flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
