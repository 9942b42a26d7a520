"""Configuration of the hierarchical memory (section ``hierarchy``)."""

from __future__ import annotations

from dataclasses import dataclass

from gem_occ_ros.config import ConfigSection, param

__all__ = ["HierarchyConfig"]


@dataclass
class HierarchyConfig(ConfigSection):
    """Local cache, room-level submaps and building graph."""

    enabled: bool = param(True, "Hierarchical memory (false = one flat Gaussian store)")
