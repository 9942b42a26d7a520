"""Configuration of the ROS 2 node and its pipeline (section ``node``); plain data, no rclpy import.

The same section drives ``gem_occ_node`` and the offline replay (``MappingPipeline``), so replay
synchronizes, queues and drops exactly as the node would.
"""

from __future__ import annotations

from dataclasses import dataclass

from gem_occ_ros.config_section import ConfigSection, param
from gem_occ_ros.errors import ConfigError

__all__ = ["DEPTH_TRANSPORTS", "IMAGE_TRANSPORTS", "NodeConfig"]

IMAGE_TRANSPORTS = ("raw", "compressed")
"""Colour transports (image_transport's names): the topic is <cam>/image, or <cam>/image/compressed."""
DEPTH_TRANSPORTS = ("raw", "compressedDepth")
"""Depth transports: the topic is <cam>/depth, or <cam>/depth/compressedDepth."""


@dataclass
class NodeConfig(ConfigSection):
    """Queues, synchronization, QoS, outputs and services of ``gem_occ_node``."""

    # --- queue between the callbacks and the worker
    queue_size: int = param(4, "Frames waiting for the worker; beyond it the policy drops", min=1, max=1000)
    queue_policy: str = param(
        "drop_oldest",
        "When the worker falls behind: drop_oldest keeps a FIFO of queue_size frames and drops the oldest; "
        "keep_latest keeps only the newest waiting frame (lowest latency)",
        choices=("drop_oldest", "keep_latest"),
    )
    # --- stamp synchronization
    sync_slop: float = param(
        0.02,
        "Approximate stamp match (s): a stream's nearest message within this of the image matches",
        min=0.0,
        max=5.0,
    )
    sync_timeout: float = param(
        0.5,
        "Wait (s, in message time or wall time) for a required stream (pose / TF, camera_info) before the frame "
        "is dropped and counted",
        min=0.0,
        max=60.0,
    )
    optional_timeout: float = param(
        0.1, "Wait (s) for an optional stream (depth, semantic) before the frame goes on without it", min=0.0, max=60.0
    )
    stream_idle_timeout: float = param(
        2.0,
        "A stream silent for longer than this (s) is not waited for (e.g. a camera without a semantic topic, "
        "a camera_info published once)",
        min=0.0,
        max=3600.0,
    )
    camera_info_latest: bool = param(
        True, "Use the latest camera_info when none is within sync_slop of the image (intrinsics rarely change)"
    )
    max_pending: int = param(
        30, "Images per camera waiting for their streams; beyond it the oldest is dropped and counted", min=1
    )
    # --- TF (pose_source: tf)
    tf_cache_time: float = param(
        10.0, "Seconds of /tf history kept for interpolation (/tf_static never expires)", min=0.1
    )
    tf_tolerance: float = param(
        0.0,
        "A stamp up to this (s) outside the /tf history uses the nearest transform instead of failing",
        min=0.0,
        max=10.0,
    )
    # --- input QoS
    input_reliability: str = param(
        "best_effort",
        "QoS reliability of the camera inputs (best_effort = sensor data; reliable to match a reliable-only publisher)",
        choices=("best_effort", "reliable"),
    )
    input_depth: int = param(5, "QoS history depth of each camera input", min=1, max=1000)
    # --- input formats
    image_transport: list[str] = param(
        ["raw"],
        "Colour transport per camera (one entry = every camera): raw subscribes <cam>/image (sensor_msgs/Image); "
        "compressed subscribes <cam>/image/compressed (sensor_msgs/CompressedImage, JPEG or PNG), as "
        "image_transport names it",
    )
    depth_transport: list[str] = param(
        ["raw"],
        "Depth transport per camera (one entry = every camera): raw subscribes <cam>/depth (sensor_msgs/Image); "
        "compressedDepth subscribes <cam>/depth/compressedDepth (image_transport's 16-bit PNG behind a 12-byte "
        "header)",
    )
    depth_scale: float = param(
        1000.0, "Units per metre of integer (16UC1) depth images: 1000 = millimetres (REP 118)", min=1e-6
    )
    label_map: str = param(
        "",
        "YAML file mapping the label ids of <cam>/semantic onto the 11 classes (e.g. config/label_maps/nyu40.yaml); "
        "empty = the labels already use the 11 classes",
    )
    # --- outputs
    publish_scope: str = param(
        "local",
        "Region of gem_occ/occupied_voxels: local = a box around the latest camera; submap = the active submap; "
        "map = the whole map",
        choices=("local", "submap", "map"),
    )
    publish_resolution: float = param(0.05, "Voxel size (m) of gem_occ/occupied_voxels", min=0.005, max=2.0)
    local_radius: float = param(4.0, "Half-width (m) of the local publish box around the camera", min=0.1, max=100.0)
    max_publish_cells: int = param(
        1_000_000, "Grid cells a published cloud may sample; a larger scope is cropped around the camera", min=1
    )
    grid_scope: str = param(
        "local",
        "Region of gem_occ/occupancy_grid (published with the voxel cloud): local = a square of local_radius around "
        "the latest camera; map = the whole map; off = not published",
        choices=("local", "map", "off"),
    )
    grid_period: float = param(
        5.0,
        "Seconds between two gem_occ/occupancy_grid messages (sent with a voxel cloud once this has passed); the "
        "projection holds the map for about 0.2 s per 8 x 8 m, so a grid with every cloud slows integration; "
        "0 = with every cloud",
        min=0.0,
        max=3600.0,
    )
    grid_resolution: float = param(0.05, "Cell size (m) of gem_occ/occupancy_grid", min=0.01, max=2.0)
    grid_min_z: float = param(
        0.1, "Bottom (m, map frame) of the height band projected into the grid", min=-100.0, max=100.0
    )
    grid_max_z: float = param(
        1.8, "Top (m, map frame) of the height band projected into the grid", min=-100.0, max=100.0
    )
    diagnostics_period: float = param(1.0, "Period (s) of /diagnostics", min=0.1, max=3600.0)
    warn_period: float = param(5.0, "The same warning is logged at most once per this many seconds", min=0.0)
    # --- services
    max_query_cells: int = param(
        4_000_000, "query_occupancy refuses requests of more points or box cells than this", min=1
    )
    max_waiting_queries: int = param(
        16,
        "query_occupancy calls in line at once (answered one at a time); more are answered success=false "
        "'busy' at once",
        min=1,
        max=256,
    )
    query_wait_timeout: float = param(
        10.0,
        "A query_occupancy call that has waited this many seconds for its turn is answered success=false 'busy'",
        min=0.1,
        max=3600.0,
    )
    read_view_hold: float = param(
        2.0,
        "For this many seconds after a query_occupancy call, every integrated frame leaves a copy of the map for "
        "the readers (queries, published outputs): they answer the map after the last complete frame at once "
        "instead of waiting for the frame in flight; 0 = no copies (readers wait for the frame in flight)",
        min=0.0,
        max=3600.0,
    )
    query_threads: int = param(
        1,
        "Kernel threads of the node's point and box reads (query_occupancy calls, the published cloud; clamped to "
        "the cores): 1 keeps a read from waiting for a core the integrating worker's kernels hold, and a read of up "
        "to about 1e5 points is no faster with more",
        min=1,
        max=64,
    )
    gil_switch_interval: float = param(
        0.001,
        "Python's GIL switch interval (s) in the gem_occ_node process: a thread coming back from a compiled kernel "
        "(a query, the worker) waits up to this long for the GIL while another thread runs Python, once per kernel "
        "call; Python's own 0.005 makes a read that calls a dozen kernels wait tens of ms behind the executor",
        min=0.0001,
        max=0.1,
    )
    autosave_period: float = param(0.0, "Save the map to autosave_path every this many seconds; 0 = never", min=0.0)
    autosave_on_shutdown: bool = param(False, "Save the map to autosave_path when the node shuts down")
    autosave_path: str = param("autosave.gemocc", "Autosave file, relative to map_dir")
    autosave_keep: int = param(
        3, "Snapshots kept: autosave_path is the newest, <autosave_path>.1 .. .<keep-1> the older ones", min=1, max=100
    )
    resume: bool = param(
        False,
        "At start, load the newest valid snapshot (autosave_path, then its older ones) from map_dir; a corrupt or "
        "truncated one is skipped with a message",
    )
    # --- input checks
    max_pose_speed: float = param(
        10.0,
        "A pose that moves faster than this (m/s) from the previous frame is rejected (counted); 0 = no check",
        min=0.0,
    )
    stamp_backwards: str = param(
        "reject",
        "A frame older than the newest integrated one: reject drops it (counted); reset clears the map and the /tf "
        "history first, keeping /tf_static (a restarted bag or simulation)",
        choices=("reject", "reset"),
    )

    def validate(self, *, prefix: str = "") -> None:
        if not self.autosave_path:
            raise ConfigError(f"{prefix}autosave_path: must not be empty")
        for name, allowed in (("image_transport", IMAGE_TRANSPORTS), ("depth_transport", DEPTH_TRANSPORTS)):
            values = getattr(self, name)
            if not values or any(v not in allowed for v in values):
                raise ConfigError(f"{prefix}{name}: {values!r}: each entry must be one of {', '.join(allowed)}")
        if self.grid_max_z <= self.grid_min_z:
            raise ConfigError(f"{prefix}grid_max_z: {self.grid_max_z} must be above grid_min_z {self.grid_min_z}")

    def transport(self, name: str, index: int) -> str:
        """The ``image_transport`` or ``depth_transport`` entry of camera number ``index``."""
        values: list[str] = getattr(self, name)
        return values[0] if len(values) == 1 else values[index]
