"""A client of a running ``gem_occ_node``: publishes frames, calls its services, reads its outputs.

Used by the integration tests and ``gem-occ bench node``; spins its own executor in a background thread.
"""

from __future__ import annotations

import array
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point, PoseStamped
from rclpy.client import Client
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

import msg_adapters as ma
from gem_occ_interfaces.msg import SubmapGraph
from gem_occ_interfaces.srv import LoadMap, QueryOccupancy, SaveMap
from gem_occ_ros.ros.feed import frame_messages, tf_message
from gem_occ_ros.ros.qos import map_output_qos, tf_qos, tf_static_qos
from gem_occ_ros.sync import PUBLISH_ORDER
from gem_occ_ros.types import Observation

__all__ = ["GemOccClient", "serialization_ms"]

_TYPES = {"image": Image, "camera_info": CameraInfo, "pose": PoseStamped, "depth": Image, "semantic": Image}


def serialization_ms(msg: Any, *, repeat: int = 10) -> tuple[float, float]:
    """Median ms rclpy takes to serialize ``msg`` and to deserialize it again, in this process (no DDS).

    What a service call pays on both ends besides the transport: the deserialization of a request is done by
    rclpy before the node's handler runs.
    """
    from rclpy.serialization import deserialize_message, serialize_message

    ser, de = [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        raw = serialize_message(msg)
        t1 = time.perf_counter()
        deserialize_message(raw, type(msg))
        ser.append(t1 - t0)
        de.append(time.perf_counter() - t1)
    return 1e3 * float(np.median(ser)), 1e3 * float(np.median(de))


class GemOccClient:
    """Talks to ``gem_occ_node`` over DDS.

    Received outputs are kept in bounded deques (``clouds``, ``graphs``, ``graph_markers``: the latest
    ``keep`` of each, newest last); ``cloud_count`` / ``graph_count`` count all that arrived.

    Args:
        cameras: Camera namespaces to publish for.
        context: rclpy Context (default: the global one, which must be initialised).
        reliable: Publish inputs reliably (the node's best-effort subscriptions accept both).
        keep: How many of the latest clouds, graphs and marker arrays to keep (a long run at the publish rate
            would otherwise hold every map the node ever sent).
    """

    def __init__(
        self, cameras: list[str] | None = None, *, context: Context | None = None, reliable: bool = True, keep: int = 8
    ) -> None:
        if keep < 1:
            raise ValueError(f"keep: must be at least 1, got {keep}")
        self.cameras = cameras or ["camera"]
        self.node = rclpy.create_node("gem_occ_client", context=context)
        qos = QoSProfile(
            depth=10, reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT
        )
        self.pubs = {
            (cam, s): self.node.create_publisher(t, f"{cam}/{s}", qos)
            for cam in self.cameras
            for s, t in _TYPES.items()
        }
        self.tf_pub = self.node.create_publisher(TFMessage, "/tf", tf_qos())
        self.tf_static_pub = self.node.create_publisher(TFMessage, "/tf_static", tf_static_qos())
        self._lock = threading.Lock()
        self.clouds: deque[PointCloud2] = deque(maxlen=keep)
        self.graphs: deque[SubmapGraph] = deque(maxlen=keep)
        self.graph_markers: deque[MarkerArray] = deque(maxlen=keep)
        self.cloud_count = self.graph_count = 0
        self.diagnostics: dict[str, str] = {}
        self.diag_count = 0
        self.node.create_subscription(PointCloud2, "gem_occ/occupied_voxels", self._on_cloud, map_output_qos())
        self.node.create_subscription(SubmapGraph, "gem_occ/submap_graph", self._on_graph, map_output_qos())
        self.node.create_subscription(MarkerArray, "gem_occ/submap_graph_markers", self._on_markers, map_output_qos())
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)
        self.query_client = self.node.create_client(QueryOccupancy, "gem_occ/query_occupancy")
        self.save_client = self.node.create_client(SaveMap, "gem_occ/save_map")
        self.load_client = self.node.create_client(LoadMap, "gem_occ/load_map")
        self.reset_client = self.node.create_client(Trigger, "gem_occ/reset")
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.spin_error: Exception | None = None
        self._spin = threading.Thread(target=self._spin_loop, daemon=True)
        self._running = True
        self._spin.start()

    def _spin_loop(self) -> None:
        while self._running:
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception as exc:
                if not self._running or not self.executor.context.ok():
                    return  # shutting down
                import traceback

                traceback.print_exc()
                self.spin_error = exc

    def close(self) -> None:
        """Stop spinning and destroy the node."""
        self._running = False
        self._spin.join(timeout=5.0)
        self.executor.shutdown()
        self.node.destroy_node()

    # ------------------------------------------------------------------ outputs
    def _on_cloud(self, msg: PointCloud2) -> None:
        with self._lock:
            self.clouds.append(msg)
            self.cloud_count += 1

    def _on_graph(self, msg: SubmapGraph) -> None:
        with self._lock:
            self.graphs.append(msg)
            self.graph_count += 1

    def _on_markers(self, msg: MarkerArray) -> None:
        with self._lock:
            self.graph_markers.append(msg)

    def latest_cloud(self) -> PointCloud2 | None:
        """The last occupied_voxels cloud received (None before any)."""
        with self._lock:
            return self.clouds[-1] if self.clouds else None

    def latest_graph(self) -> tuple[SubmapGraph | None, MarkerArray | None, int]:
        """The last SubmapGraph and MarkerArray received (None before any) and how many graphs arrived in all."""
        with self._lock:
            graph = self.graphs[-1] if self.graphs else None
            markers = self.graph_markers[-1] if self.graph_markers else None
            return graph, markers, self.graph_count

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name.endswith(": pipeline"):
                with self._lock:
                    self.diagnostics = {kv.key: kv.value for kv in st.values}
                    level = st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)
                    self.diagnostics["_level"] = str(level)
                    self.diagnostics["_message"] = st.message
                    self.diag_count += 1

    def diag(self, key: str, default: float = 0.0) -> float:
        """A numeric value of the latest pipeline diagnostics."""
        with self._lock:
            v = self.diagnostics.get(key)
        return float(v) if v is not None else default

    def wait_for(self, predicate: Callable[[], bool], timeout: float, *, what: str = "condition") -> None:
        """Poll ``predicate`` until true; AssertionError naming ``what`` after ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return
            time.sleep(0.05)
        raise AssertionError(f"timed out after {timeout} s waiting for {what}; diagnostics: {self.diagnostics}")

    # ------------------------------------------------------------------- inputs
    def wait_for_node(self, timeout: float = 120.0) -> None:
        """Wait until the node subscribes to our input topics and its services are up.

        The node opens both only after its kernel warm-up (up to a minute on the first start after an
        install, when numba compiles them), so from then on it reads what is sent.
        """
        self.wait_for(
            lambda: all(pub.get_subscription_count() > 0 for (_, s), pub in self.pubs.items() if s not in ("pose",)),
            timeout,
            what="the node's subscriptions",
        )
        for cl in (self.query_client, self.save_client, self.load_client, self.reset_client):
            if not cl.wait_for_service(timeout_sec=timeout):
                raise AssertionError(f"service {cl.srv_name} never appeared")
        # Discovery is asymmetric: our writer may see the reader before the reader has matched our writer,
        # and a best-effort reader does not recover samples sent in that gap.
        time.sleep(0.5)

    def publish_frame(
        self, obs: Observation, *, camera: str = "camera", pose: bool = True, semantic: bool = True, **kw: Any
    ) -> None:
        """Publish one observation's messages (camera_info, pose, depth, semantic, then the image)."""
        msgs = frame_messages(obs, semantic=semantic, **kw)
        for stream in PUBLISH_ORDER:
            if stream in msgs and (pose or stream != "pose"):
                self.pubs[(camera, stream)].publish(msgs[stream])

    def publish_tf(self, transforms: list[tuple[str, str, float, np.ndarray]], *, static: bool = False) -> None:
        """Publish (parent, child, stamp s, T_parent_child) on /tf or /tf_static."""
        (self.tf_static_pub if static else self.tf_pub).publish(tf_message(transforms))

    # ----------------------------------------------------------------- services
    def call(self, client: Client, request: object, timeout: float = 30.0) -> Any:
        """Call a service and wait for the response (the background thread spins).

        The response is of the client's service type, which rosidl's generated classes do not tell a type checker.
        """
        done = threading.Event()
        future = client.call_async(request)
        # Woken by the spinning thread when the answer arrives: polling would add up to a poll period to
        # every call's measured latency.
        future.add_done_callback(lambda _: done.set())
        if not done.wait(timeout):
            client.remove_pending_request(future)
            raise AssertionError(f"service {client.srv_name} did not answer within {timeout} s")
        return future.result()

    @staticmethod
    def points_request(
        points: np.ndarray, *, frame_id: str = "", stamp: float | None = None, packed: bool = True
    ) -> QueryOccupancy.Request:
        """A query_occupancy request for explicit points (build once, call with :meth:`query` many times).

        Args:
            points: (N, 3) points.
            frame_id: Their frame (empty: the map frame).
            stamp: Their time (for a frame other than the map frame), seconds.
            packed: Send them in ``points_xyz`` (one float64 block); False: as ``geometry_msgs/Point`` objects,
                which rclpy converts one by one on both sides.
        """
        req = QueryOccupancy.Request()
        req.header.frame_id = frame_id
        if stamp is not None:
            req.header.stamp = ma.sec_to_stamp(stamp)
        xyz = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        if packed:
            req.points_xyz = array.array("d", xyz.tobytes())
        else:
            req.points = [Point(x=x, y=y, z=z) for x, y, z in xyz.tolist()]
        return req

    def query(self, request: QueryOccupancy.Request) -> QueryOccupancy.Response:
        """Call query_occupancy with a request built beforehand."""
        return self.call(self.query_client, request)

    def query_points(
        self, points: np.ndarray, *, frame_id: str = "", stamp: float | None = None
    ) -> QueryOccupancy.Response:
        """query_occupancy with explicit points."""
        return self.query(self.points_request(points, frame_id=frame_id, stamp=stamp))

    def query_box(
        self,
        bbox_min: Sequence[float] | np.ndarray,
        bbox_max: Sequence[float] | np.ndarray,
        resolution: float,
        *,
        frame_id: str = "",
    ) -> QueryOccupancy.Response:
        """query_occupancy over a box."""
        req = QueryOccupancy.Request()
        req.header.frame_id = frame_id
        req.bbox_min = Point(x=float(bbox_min[0]), y=float(bbox_min[1]), z=float(bbox_min[2]))
        req.bbox_max = Point(x=float(bbox_max[0]), y=float(bbox_max[1]), z=float(bbox_max[2]))
        req.resolution = float(resolution)
        return self.call(self.query_client, req)

    def save(self, path: str) -> SaveMap.Response:
        """save_map."""
        return self.call(self.save_client, SaveMap.Request(path=path))

    def load(self, path: str) -> LoadMap.Response:
        """load_map."""
        return self.call(self.load_client, LoadMap.Request(path=path))

    def reset(self) -> Trigger.Response:
        """reset."""
        return self.call(self.reset_client, Trigger.Request())
