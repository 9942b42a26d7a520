"""QoS profiles of ``gem_occ_node``: sensor-data inputs (configurable), latched map outputs, tf2-compatible TF."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from gem_occ_ros.node_config import NodeConfig

__all__ = ["SERVICE_DEPTH", "grid_qos", "input_qos", "map_output_qos", "service_qos", "tf_qos", "tf_static_qos"]

SERVICE_DEPTH = 100
"""Requests a service holds while it answers one at a time: the rmw default of 10 drops the oldest waiting
request when more than 10 clients call at once (the caller never gets an answer)."""


def input_qos(cfg: NodeConfig) -> QoSProfile:
    """Camera inputs: best effort by default (matches reliable and best-effort publishers), volatile."""
    reliability = ReliabilityPolicy.RELIABLE if cfg.input_reliability == "reliable" else ReliabilityPolicy.BEST_EFFORT
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=cfg.input_depth,
        reliability=reliability,
        durability=DurabilityPolicy.VOLATILE,
    )


def map_output_qos() -> QoSProfile:
    """Map outputs: reliable + transient local, so a late subscriber (RViz) gets the last map at once."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def grid_qos() -> QoSProfile:
    """gem_occ/occupancy_grid as Nav2 reads a map (map_server's profile: reliable, transient local, depth 1).

    The map outputs' profile: a costmap's static layer or RViz started later gets the last grid at once.
    """
    return map_output_qos()


def tf_qos() -> QoSProfile:
    """/tf as tf2_ros listens to it (reliable, depth 100)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE)


def tf_static_qos() -> QoSProfile:
    """/tf_static as tf2_ros listens to it: transient local, so transforms published before we started arrive."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=100,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def service_qos() -> QoSProfile:
    """The map services: reliable, volatile, a request history of :data:`SERVICE_DEPTH`."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=SERVICE_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )
