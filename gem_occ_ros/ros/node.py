"""``gem_occ_node``: the GEM-Occ online semantic occupancy mapper as a ROS 2 node.

Run: ``gem_occ_node --ros-args --params-file config/gem_occ.yaml``. Topic, service and parameter names
are those of docs/interfaces.md. Subscription callbacks only hand messages to the :class:`MappingPipeline`
(synchronize + enqueue); one worker thread integrates; a MultiThreadedExecutor keeps services and
timers answering while a frame integrates (the map is behind the pipeline's lock).
"""

from __future__ import annotations

import gc
import math
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid, Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription
from rclpy.timer import Timer
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, PointCloud2
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

import msg_adapters as ma
from gem_occ_interfaces.msg import SubmapGraph
from gem_occ_interfaces.srv import LoadMap, QueryOccupancy, SaveMap
from gem_occ_ros import snapshots
from gem_occ_ros.config import NODE_NAME, MapperConfig
from gem_occ_ros.errors import ConfigError, GemOccError
from gem_occ_ros.pipeline import MappingPipeline
from gem_occ_ros.pipeline.gil_probe import GilProbe
from gem_occ_ros.pipeline.query_gate import QueryGate
from gem_occ_ros.ros.diagnostics import DiagnosticsReporter
from gem_occ_ros.ros.graph import graph_markers, submap_graph_msg
from gem_occ_ros.ros.params import check_changes, declare_config

if TYPE_CHECKING:
    from builtin_interfaces.msg import Time

    from gem_occ_ros.mapper import Mapper
from gem_occ_ros.ros.qos import grid_qos, input_qos, map_output_qos, service_qos, tf_qos, tf_static_qos
from gem_occ_ros.ros.services import MapServices, resolve_map_path, service_callback
from gem_occ_ros.sync import INPUT_ORDER

__all__ = ["GemOccNode", "camera_input_topics", "main"]

_POLL_PERIOD = 0.05  # s: wall-clock timeouts of the synchronizer when streams stop


def camera_input_topics(cfg: MapperConfig, index: int) -> list[tuple[str, str, type]]:
    """(stream, topic relative to the camera namespace, message type) of camera number ``index``'s inputs.

    The colour and depth transports follow image_transport's naming (``image/compressed``,
    ``depth/compressedDepth``); the pose is a PoseStamped (``pose_source: topic``), an Odometry (``odom``) or
    not subscribed (``tf``).
    """
    nc = cfg.node
    compressed_image = nc.transport("image_transport", index) == "compressed"
    compressed_depth = nc.transport("depth_transport", index) == "compressedDepth"
    by_stream: dict[str, tuple[str, type] | None] = {
        "image": ("image/compressed", CompressedImage) if compressed_image else ("image", Image),
        "camera_info": ("camera_info", CameraInfo),
        "depth": ("depth/compressedDepth", CompressedImage) if compressed_depth else ("depth", Image),
        "semantic": ("semantic", Image),
        "pose": {"topic": ("pose", PoseStamped), "odom": ("pose", Odometry)}.get(cfg.pose_source),
    }
    return [(stream, *entry) for stream in INPUT_ORDER if (entry := by_stream[stream]) is not None]


_OTHER_GROUP_THREADS = 4  # inputs, save/load/reset, outputs, diagnostics: one thread each


class GemOccNode(Node):
    """The mapper node: parameters, inputs, worker, outputs, services.

    Args:
        mapper: Optional Mapper to use instead of a new one (tests, embedding).
        **node_kwargs: Passed to ``rclpy.node.Node`` (``context``, ``cli_args``, ``parameter_overrides`` ...).

    Raises:
        ConfigError: a parameter is missing, of the wrong type or out of range (named in the message).
    """

    def __init__(self, *, mapper: Mapper | None = None, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        try:
            self.config: MapperConfig = declare_config(self)
        except ConfigError:
            self.destroy_node()  # no half-configured node left in the graph
            raise
        cfg, nc = self.config, self.config.node
        self.map_dir = Path(cfg.map_dir).expanduser().resolve()
        self.pipeline = MappingPipeline(cfg, mapper=mapper, on_warning=self.get_logger().warning)
        self.map_services = MapServices(
            self.pipeline,
            map_dir=self.map_dir,
            max_query_cells=nc.max_query_cells,
            gate=QueryGate(max_waiting=nc.max_waiting_queries, max_wait=nc.query_wait_timeout),
            logger=self.get_logger(),
        )
        self._diag = DiagnosticsReporter(NODE_NAME)
        self._published_version = -1
        self._published_pose: np.ndarray | None = None
        self._saved_version = 0
        self._grid_sent = -math.inf  # monotonic time of the last grid
        self._grid_stale = False  # the map or camera changed since the last grid
        self._publish_ms = {"cloud": 0.0, "graph": 0.0, "grid": 0.0}  # the last publish of each, for /diagnostics

        # Warm up first, then open the inputs and services: the first warm-up after an install compiles the
        # numba kernels (~45 s), and a node whose topics exist while it cannot spin loses whatever is sent
        # meanwhile (a bag played as soon as the topics appear). Clients wait for the subscriptions.
        self.get_logger().info(
            "warming up the mapping kernels before opening topics and services "
            "(the first start after an install compiles them: up to a minute; later starts ~1 s)"
        )
        warm = self.pipeline.warm_up()
        self._gil_probe = GilProbe()
        self._gil_probe.start()
        if nc.resume:  # before the topics open: no frame is integrated into the map a snapshot then replaces
            self.resume()

        # Callback groups: inputs (cheap, sequential), services, and outputs can run at the same time.
        self._inputs = MutuallyExclusiveCallbackGroup()
        self._srv_group = MutuallyExclusiveCallbackGroup()
        # Queries wait in map_services.gate, not in the executor: each waiting call holds one executor thread,
        # so the executor has a thread for every place in the line besides those of the other groups.
        self._query_group = ReentrantCallbackGroup()
        self._out_group = MutuallyExclusiveCallbackGroup()
        self._diag_group = MutuallyExclusiveCallbackGroup()  # never starved by a slow cloud

        out_qos = map_output_qos()
        self.cloud_pub = self.create_publisher(PointCloud2, "gem_occ/occupied_voxels", out_qos)
        self.graph_pub = self.create_publisher(SubmapGraph, "gem_occ/submap_graph", out_qos)
        self.markers_pub = self.create_publisher(MarkerArray, "gem_occ/submap_graph_markers", out_qos)
        # Created whatever node.grid_scope says: a scope switched on at run time publishes on it.
        self.grid_pub = self.create_publisher(OccupancyGrid, "gem_occ/occupancy_grid", grid_qos())
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)

        self._stop = threading.Event()
        self._worker = threading.Thread(target=self._work, name="gem_occ_worker", daemon=True)
        self._worker.start()

        qos = input_qos(nc)
        handlers = {
            "image": self.pipeline.on_image,
            "camera_info": self.pipeline.on_camera_info,
            "depth": self.pipeline.on_depth,
            "semantic": self.pipeline.on_semantic,
            "pose": self.pipeline.on_pose,
        }
        inputs = []
        for i, cam in enumerate(cfg.cameras):
            topics = camera_input_topics(cfg, i)
            subs = [
                self._subscribe(msg_type, f"{cam}/{suffix}", qos, cam, handlers[stream])
                for stream, suffix, msg_type in topics
            ]
            inputs.append(", ".join(sub.topic_name for sub in subs))
        if cfg.pose_source in ("tf", "odom"):  # odom: TF relates the odometry's child frame to the camera
            self.create_subscription(
                TFMessage, "/tf", self._guard(lambda m: self.pipeline.on_tf(m, static=False)), tf_qos(),
                callback_group=self._inputs,
            )  # fmt: skip
            self.create_subscription(
                TFMessage, "/tf_static", self._guard(lambda m: self.pipeline.on_tf(m, static=True)),
                tf_static_qos(), callback_group=self._inputs,
            )  # fmt: skip
            inputs.append("/tf, /tf_static")
        self.create_timer(_POLL_PERIOD, self._guard(lambda: self.pipeline.poll()), callback_group=self._inputs)

        self._publish_timer: Timer | None = None
        self._set_publish_rate(cfg.publish_rate)
        self.create_timer(nc.diagnostics_period, self._guard(self.publish_diagnostics), callback_group=self._diag_group)
        if nc.autosave_period > 0:
            self.create_timer(nc.autosave_period, self._guard(self._autosave_tick), callback_group=self._out_group)

        s, log = self.map_services, self.get_logger()
        services = []
        for srv_type, name, answer, group in (
            (QueryOccupancy, "query_occupancy", s.query, self._query_group),
            (SaveMap, "save_map", s.save, self._srv_group),
            (LoadMap, "load_map", s.load, self._srv_group),
            (Trigger, "reset", s.reset, self._srv_group),
        ):
            # Every callback answers: an unexpected error is logged with its traceback and answered success=false.
            srv = self.create_service(
                srv_type,
                f"gem_occ/{name}",
                service_callback(name, answer, log),
                qos_profile=service_qos(),
                callback_group=group,
            )
            services.append(srv.service_name)

        # Run-time parameter changes (ros2 param set): checked before rclpy stores them, applied after.
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        self.get_logger().info(
            f"ready: {len(cfg.cameras)} camera(s), topics {'; '.join(inputs)} (pose from {cfg.pose_source}, "
            f"inputs {nc.input_reliability}, queue {nc.queue_size} {nc.queue_policy}); services {', '.join(services)}; "
            f"map frame {cfg.map_frame!r}, map_dir {self.map_dir}; kernels warmed up in {warm:.1f} s"
        )

    # ---------------------------------------------------------------- plumbing
    def _guard(self, fn: Callable[..., None]) -> Callable[..., None]:
        """Wrap a callback so that a bad message or a bug is logged (rate-limited), not fatal to the executor."""

        def wrapped(*args: Any) -> None:
            try:
                fn(*args)
            except GemOccError as exc:
                self.get_logger().warning(f"{exc}", throttle_duration_sec=5.0)
            except Exception as exc:
                self.get_logger().error(
                    f"{type(exc).__name__}: {exc}\n" + "".join(traceback.format_exception(exc)).rstrip(),
                    throttle_duration_sec=5.0,
                )

        return wrapped

    def _subscribe(
        self, msg_type: type, topic: str, qos: QoSProfile, cam: str, handler: Callable[[str, Any], None]
    ) -> Subscription:
        return self.create_subscription(
            msg_type, topic, self._guard(lambda msg: handler(cam, msg)), qos, callback_group=self._inputs
        )

    def _work(self) -> None:
        while not self._stop.is_set():
            try:
                self.pipeline.process_next(timeout=0.1)
            except Exception as exc:  # the pipeline counts frame errors; this is a last resort
                self.get_logger().error(f"worker: {type(exc).__name__}: {exc}", throttle_duration_sec=5.0)

    def _stamp(self) -> Time:
        ns = self.pipeline.last_stamp_ns
        return ma.ns_to_stamp(ns) if ns else self.get_clock().now().to_msg()

    # -------------------------------------------------------------- parameters
    def _check_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        try:
            check_changes(self.config, parameters)
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters: list[Parameter]) -> None:
        changes = check_changes(self.config, parameters)
        if not changes:
            return
        self.pipeline.update_settings(changes)
        self._published_version = -1  # the next publish tick sends the outputs with the new settings
        self._grid_sent = -math.inf  # the grid too, whatever node.grid_period says
        if "publish_rate" in changes:
            self._set_publish_rate(self.config.publish_rate)
        self.get_logger().info("parameters changed: " + ", ".join(f"{k} = {v!r}" for k, v in changes.items()))

    def _set_publish_rate(self, rate: float) -> None:
        """Run the publish timer at ``rate`` Hz; 0 stops it."""
        if rate <= 0:
            if self._publish_timer is not None:
                self._publish_timer.cancel()
        elif self._publish_timer is None:
            self._publish_timer = self.create_timer(
                1.0 / rate, self._guard(self.publish_map), callback_group=self._out_group
            )
        else:
            self._publish_timer.timer_period_ns = round(1e9 / rate)
            self._publish_timer.reset()

    # ----------------------------------------------------------------- outputs
    def publish_map(self, *, force: bool = False) -> None:
        """Publish occupied voxels, the submap graph and its markers when the map or the camera changed, and the
        occupancy grid (unless ``node.grid_scope`` is off) once ``node.grid_period`` has passed since the last
        one: a change the period held back goes out at the first tick after it, even with no change since."""
        version, pose = self.pipeline.map_version, self.pipeline.last_pose
        moved = pose is not None and (
            self._published_pose is None or np.linalg.norm(pose[:3, 3] - self._published_pose[:3, 3]) > 0.25
        )
        cfg, stamp = self.config, self._stamp()
        if force or version != self._published_version or moved:
            self._published_version = version
            self._published_pose = None if pose is None else pose.copy()
            t0 = time.perf_counter()
            xyz, labels, p_occ = self.pipeline.occupied_voxels()
            self.cloud_pub.publish(ma.voxels_to_pointcloud2(xyz, labels, p_occ, stamp=stamp, frame_id=cfg.map_frame))
            t1 = time.perf_counter()
            submaps, edges, active = self.pipeline.submap_graph()
            graph = submap_graph_msg(submaps, edges, active=active, frame_id=cfg.map_frame, stamp=stamp)
            self.graph_pub.publish(graph)
            self.markers_pub.publish(graph_markers(graph))
            self._publish_ms["cloud"] = 1e3 * (t1 - t0)
            self._publish_ms["graph"] = 1e3 * (time.perf_counter() - t1)
            self._grid_stale = True
        # Last: a grid the box query refuses (a band too large to sample) holds back none of the others.
        now = time.monotonic()
        if self._grid_stale and (force or now - self._grid_sent >= cfg.node.grid_period):
            self._grid_stale = False
            t2 = time.perf_counter()
            grid = self.pipeline.occupancy_grid()
            if grid is not None:
                self._grid_sent = now
                stamp_ns = ma.stamp_to_ns(stamp)
                self.grid_pub.publish(ma.occupancy_grid_msg(grid, stamp_ns=stamp_ns, frame_id=cfg.map_frame))
                self._publish_ms["grid"] = 1e3 * (time.perf_counter() - t2)

    def publish_diagnostics(self) -> None:
        """Publish /diagnostics from the pipeline counters."""
        lat = list(self.map_services.query_latencies)
        gate = self.map_services.gate.counts()
        extra = {
            "query_ms_last": 1e3 * lat[-1] if lat else 0.0,
            "query_ms_max": 1e3 * max(lat) if lat else 0.0,
            "query_ms_p95": 1e3 * float(np.percentile(lat, 95)) if lat else 0.0,
            "queries": gate.admitted,
            "queries_waiting": gate.waiting,
            "queries_busy.line_full": gate.refused_full,
            "queries_busy.wait_timeout": gate.refused_timeout,
            "query_wait_ms_max": 1e3 * gate.max_wait_s,
            **{f"query_ms_mean.{k}": v for k, v in self.map_services.query_parts_mean().items()},
            **{f"query_ms_slowest.{k}": v for k, v in self.map_services.query_parts_slowest().items()},
            "gil_switch_ms": 1e3 * sys.getswitchinterval(),
            **{f"gil_wait_ms.{k}": v for k, v in self._gil_probe.delays_ms().items()},
            **{f"publish_ms.{k}": v for k, v in self._publish_ms.items()},
        }
        stats = self.pipeline.stats()
        msg = self._diag.build(stats, time.monotonic(), stamp=self.get_clock().now().to_msg(), extra=extra)
        self.diag_pub.publish(msg)

    def _autosave_tick(self) -> None:
        if self.pipeline.map_version != self._saved_version:
            self.autosave()

    def autosave(self) -> bool:
        """Write a snapshot at ``node.autosave_path`` under map_dir, keeping ``node.autosave_keep`` of them.

        Rotation order and why a kill at any moment keeps the previous snapshot: :mod:`gem_occ_ros.snapshots`.
        Returns True on success.
        """
        version = self.pipeline.map_version
        try:
            full = resolve_map_path(self.map_dir, self.config.node.autosave_path)
            snapshots.write_snapshot(full, keep=self.config.node.autosave_keep, save=self.pipeline.save)
        except Exception as exc:
            self.get_logger().error(f"autosave failed: {exc}")
            return False
        self._saved_version = version
        self.get_logger().info(f"autosaved the map to {full}")
        return True

    def resume(self) -> bool:
        """Load the newest valid snapshot of ``node.autosave_path`` (older ones when it is damaged).

        Each skipped file is logged with the reason; none at all starts an empty map. Returns True when a
        snapshot was loaded.
        """
        log = self.get_logger()
        try:
            full = resolve_map_path(self.map_dir, self.config.node.autosave_path)
        except GemOccError as exc:
            log.error(f"resume: {exc}; starting with an empty map")
            return False
        for partial in snapshots.remove_partial(full):
            log.info(f"resume: removed {partial}, left by a snapshot write that did not finish")
        found = snapshots.newest_valid(full, self.pipeline.load)
        for path, reason in found.skipped:
            log.warning(f"resume: skipped the snapshot {path}: {reason}")
        if found.path is None:
            log.warning(
                f"resume: no valid snapshot ({full} or its older {full.name}.N) in {self.map_dir}: "
                "starting with an empty map"
            )
            return False
        self._saved_version = self.pipeline.map_version  # the loaded map is on disk already
        st = self.pipeline.stats()
        older = f" (newer ones skipped: {len(found.skipped)})" if found.skipped else ""
        log.info(f"resume: loaded the snapshot {found.path}: {st.num_gaussians} Gaussians{older}")
        return True

    # ---------------------------------------------------------------- shutdown
    @property
    def executor_threads(self) -> int:
        """Threads the executor needs: one per place in the query line, and the other groups' (inputs, the other
        services, outputs, diagnostics) besides them, so a full line never holds back a frame or a cloud."""
        return _OTHER_GROUP_THREADS + self.config.node.max_waiting_queries

    def shutdown(self) -> None:
        """Stop the worker (the frame in flight finishes), drop queued frames (counted), autosave if configured."""
        self._stop.set()
        self._gil_probe.stop()
        self.pipeline.wake()
        self._worker.join(timeout=30.0)
        if self._worker.is_alive():
            self.get_logger().warning("the frame in flight did not finish within 30 s; not waiting for it")
        n = self.pipeline.discard_queued("shutdown")
        st = self.pipeline.stats()
        self.get_logger().info(
            f"shutting down: {st.integrated} frames integrated, {st.dropped} dropped "
            f"({n} still queued), {st.num_gaussians} Gaussians"
        )
        if self.config.node.autosave_on_shutdown:
            self.autosave()


def main(args: list[str] | None = None) -> int:
    """Console script ``gem_occ_node``: spin until SIGINT / SIGTERM, then shut down cleanly."""
    # Our own handlers (not rclpy's, which shut the context down at once): SIGTERM is handled like SIGINT,
    # and the shutdown below still has a valid context, so its log lines reach /rosout.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        node = GemOccNode()
    except ConfigError as exc:
        print(f"gem_occ_node: configuration error: {exc}", file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        return 2
    except GemOccError as exc:
        print(f"gem_occ_node: error: {exc}", file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        return 1
    executor = MultiThreadedExecutor(num_threads=node.executor_threads)
    executor.add_node(node)
    # The objects made so far (modules, compiled kernels, rclpy's) live as long as the process: moved out of the
    # collector's reach, they are not walked by a full collection, which holds the GIL (44 ms for the 136k objects
    # of a warmed-up mapper on this machine, during which no callback, no query and no Python of the worker runs).
    gc.freeze()
    # Process-wide, so set here and not by the node: a library embedding GemOccNode keeps its own interval.
    sys.setswitchinterval(node.config.node.gil_switch_interval)
    try:
        # spin_once with a timeout (not spin()): the main thread returns to Python often enough to see the flag.
        while not stop.is_set() and rclpy.ok():
            try:
                executor.spin_once(timeout_sec=0.1)
            except (KeyboardInterrupt, ExternalShutdownException):
                raise
            except Exception as exc:
                # A callback without its own guard raised: the executor hands it over here. Say so and keep
                # spinning; leaving the loop would stop the node and end everything it mapped.
                node.get_logger().error(
                    f"a callback raised {type(exc).__name__}: {exc}; the node keeps running\n"
                    + "".join(traceback.format_exception(exc)).rstrip(),
                    throttle_duration_sec=5.0,
                )
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        node.get_logger().info("shutdown requested")
        node.shutdown()
        executor.shutdown(timeout_sec=5.0)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
