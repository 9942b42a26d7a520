"""Configuration of the ROS 2 node (section ``node``); plain data, no rclpy import."""

from __future__ import annotations

from dataclasses import dataclass

from gem_occ_ros.config import ConfigSection, param

__all__ = ["NodeConfig"]


@dataclass
class NodeConfig(ConfigSection):
    """Queues, synchronization, QoS, outputs and services of ``gem_occ_node``."""

    queue_size: int = param(4, "Frames waiting for the worker; beyond it the policy drops", min=1, max=1000)
