"""Configuration: ``MapperConfig``, the whole configuration, read from the node's ROS 2 parameters file.

``config/gem_occ.yaml`` is a ROS 2 parameters file (``gem_occ: ros__parameters: {...}``). The same file
feeds the node (``--params-file``), ``gem-occ replay`` and the Python API (``MapperConfig.from_yaml``).
``MapperConfig`` composes the sections that live next to their code; the sections build on the parameter
machinery of :mod:`gem_occ_ros.config_section`, so this module sits on top of both.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import yaml

from gem_occ_ros.config_section import ConfigSection, ParamSpec, load_ros_params, param
from gem_occ_ros.core.config import CoreConfig
from gem_occ_ros.errors import ConfigError
from gem_occ_ros.hierarchy.config import HierarchyConfig
from gem_occ_ros.node_config import NodeConfig
from gem_occ_ros.predictor.config import PredictorConfig

# ParamSpec is re-exported: callers that walk MapperConfig().iter_parameters() name its items from here.
__all__ = ["NODE_NAME", "MapperConfig", "ParamSpec"]

NODE_NAME = "gem_occ"
"""Node name of ``gem_occ_node``: the key of its section in a ROS 2 parameters file."""


@dataclass
class MapperConfig(ConfigSection):
    """The whole configuration: top-level node inputs plus the mapper, predictor, hierarchy and node sections."""

    cameras: list[str] = param(["camera"], "Camera namespaces; messages of all cameras with one stamp form a group")
    pose_source: str = param(
        "topic",
        "Where camera poses come from: topic = <cam>/pose as geometry_msgs/PoseStamped of the optical frame in "
        "map_frame; odom = <cam>/pose as nav_msgs/Odometry (header.frame_id = map_frame, child_frame_id = the "
        "robot; the camera's offset from it looked up in /tf_static, /tf); tf = map_frame -> image frame_id from /tf",
        choices=("topic", "odom", "tf"),
    )
    map_frame: str = param("map", "Frame id of the map (outputs and query default)")
    map_dir: str = param("maps", "Folder for save_map / load_map; relative paths resolve under it")
    publish_rate: float = param(1.0, "Rate (Hz) of the occupied voxel cloud and graph outputs", min=0.0, max=100.0)
    mapper: CoreConfig = field(default_factory=CoreConfig)
    predictor: PredictorConfig = field(default_factory=PredictorConfig)
    hierarchy: HierarchyConfig = field(default_factory=HierarchyConfig)
    node: NodeConfig = field(default_factory=NodeConfig)

    def validate(self, *, prefix: str = "") -> None:
        if not self.cameras:
            raise ConfigError(f"{prefix}cameras: needs at least one camera namespace")
        if len(set(self.cameras)) != len(self.cameras):
            raise ConfigError(f"{prefix}cameras: duplicate namespaces in {self.cameras}")
        for name in ("image_transport", "depth_transport"):
            n = len(getattr(self.node, name))
            if n not in (1, len(self.cameras)):
                raise ConfigError(
                    f"{prefix}node.{name}: {n} entries for {len(self.cameras)} cameras (give one, or one per camera)"
                )

    @classmethod
    def from_yaml(cls, path: str | Path, *, node_name: str = NODE_NAME) -> MapperConfig:
        """Read a ROS 2 parameters file (``gem_occ: ros__parameters: ...``)."""
        return cls.from_dict(load_ros_params(Path(path), node_name))

    def to_yaml(self, path: str | Path, *, node_name: str = NODE_NAME) -> None:
        """Write as a ROS 2 parameters file that ``from_yaml`` and ``--params-file`` read."""
        Path(path).write_text(yaml.safe_dump({node_name: {"ros__parameters": self.to_dict()}}, sort_keys=False))
