"""Launch ``gem_occ_node`` (node ``gem_occ``) with a parameters file, a namespace and one camera's topics remapped.

A RealSense-style robot (compressed colour, aligned 16UC1 depth), with the poses from TF set in the file::

    ros2 launch gem_occ_ros gem_occ.launch.py params_file:=my_robot.yaml \\
        image_topic:=/camera/color/image_raw/compressed \\
        depth_topic:=/camera/aligned_depth_to_color/image_raw \\
        camera_info_topic:=/camera/color/camera_info use_sim_time:=true

A colour topic ending in ``/compressed`` (a depth topic ending in ``/compressedDepth``) is image_transport's
name for that transport: with ``image_transport:=auto`` (the default) the node is told to subscribe it as a
CompressedImage. An empty topic keeps the node's own name (``<camera>/image`` ...). Several cameras: list
them in the parameters file and remap each one's topics in a launch file of your own, as this one does for
``camera``.
"""

from __future__ import annotations

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchContext, LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from gem_occ_ros.config import NODE_NAME
from gem_occ_ros.node_config import DEPTH_TRANSPORTS, IMAGE_TRANSPORTS

PACKAGE = "gem_occ_ros"
EXECUTABLE = "gem_occ_node"
DEFAULT_PARAMS = ("config", "gem_occ.yaml")
"""The parameters file the package installs, under its share directory."""

# Launch argument -> (the node's stream under the camera namespace, its transport parameter, its transports).
STREAMS: dict[str, tuple[str, str | None, tuple[str, ...]]] = {
    "image_topic": ("image", "node.image_transport", IMAGE_TRANSPORTS),
    "depth_topic": ("depth", "node.depth_transport", DEPTH_TRANSPORTS),
    "camera_info_topic": ("camera_info", None, ()),
    "pose_topic": ("pose", None, ()),
    "semantic_topic": ("semantic", None, ()),
}
AUTO = "auto"


def transport_of(topic: str, transport: str, transports: tuple[str, ...]) -> str:
    """The transport of a remapped topic: ``transport`` if given, else the one its last name segment names."""
    if transport != AUTO:
        if transport not in transports:
            raise ValueError(f"transport {transport!r}: expected {AUTO} or one of {', '.join(transports)}")
        return transport
    last = topic.rstrip("/").rsplit("/", 1)[-1]
    return last if last in transports[1:] else transports[0]


def camera_remaps(
    camera: str, topics: dict[str, str], transports: dict[str, str]
) -> tuple[list[tuple[str, str]], dict[str, list[str]]]:
    """Remappings of ``camera``'s streams onto ``topics`` (argument -> topic, "" = not remapped), and the
    transport parameters they imply (``transports``: argument -> raw, compressed ... or auto)."""
    remaps: list[tuple[str, str]] = []
    params: dict[str, list[str]] = {}
    for arg, (stream, param, allowed) in STREAMS.items():
        topic = topics.get(arg, "")
        if not topic:
            continue
        source = f"{camera}/{stream}"
        if param is not None:
            transport = transport_of(topic, transports.get(arg, AUTO), allowed)
            params[param] = [transport]
            if transport != allowed[0]:
                source = f"{source}/{transport}"  # image_transport's topic of that transport
        remaps.append((source, topic))
    return remaps, params


def _node(context: LaunchContext) -> list[Node]:
    def arg(name: str) -> str:
        return LaunchConfiguration(name).perform(context)

    topics = {name: arg(name) for name in STREAMS}
    transports = {"image_topic": arg("image_transport"), "depth_topic": arg("depth_transport")}
    remaps, overrides = camera_remaps(arg("camera"), topics, transports)
    sim_time = arg("use_sim_time").strip().lower() in ("true", "1", "yes")
    return [
        Node(
            package=PACKAGE,
            executable=EXECUTABLE,
            name=NODE_NAME,
            namespace=arg("namespace"),
            parameters=[arg("params_file"), {"use_sim_time": sim_time, **overrides}],
            remappings=remaps,
            output="screen",
            emulate_tty=True,
        )
    ]


def generate_launch_description() -> LaunchDescription:
    """The launch arguments and the node."""
    default_params = os.path.join(get_package_share_directory(PACKAGE), *DEFAULT_PARAMS)
    args = [
        DeclareLaunchArgument("params_file", default_value=default_params, description="ROS 2 parameters file"),
        DeclareLaunchArgument("namespace", default_value="", description="Namespace of the node and its topics"),
        DeclareLaunchArgument(
            "camera", default_value="camera", description="The camera namespace (of parameter cameras) remapped"
        ),
        DeclareLaunchArgument(
            "image_topic",
            default_value="",
            description="Colour topic: an Image, or a CompressedImage (a name ending in /compressed)",
        ),
        DeclareLaunchArgument(
            "image_transport",
            default_value=AUTO,
            description=f"Transport of image_topic: {AUTO} (from its name) or one of {', '.join(IMAGE_TRANSPORTS)}",
        ),
        DeclareLaunchArgument(
            "depth_topic",
            default_value="",
            description="Depth topic: an Image, or image_transport's compressedDepth (a name ending in "
            "/compressedDepth)",
        ),
        DeclareLaunchArgument(
            "depth_transport",
            default_value=AUTO,
            description=f"Transport of depth_topic: {AUTO} (from its name) or one of {', '.join(DEPTH_TRANSPORTS)}",
        ),
        DeclareLaunchArgument("camera_info_topic", default_value="", description="CameraInfo topic"),
        DeclareLaunchArgument(
            "pose_topic",
            default_value="",
            description="Pose topic (PoseStamped; Odometry with pose_source: odom); unused with pose_source: tf",
        ),
        DeclareLaunchArgument("semantic_topic", default_value="", description="Label image topic (optional)"),
        DeclareLaunchArgument("use_sim_time", default_value="false", description="Use /clock (bag playback)"),
    ]
    return LaunchDescription([*args, OpaqueFunction(function=_node)])
