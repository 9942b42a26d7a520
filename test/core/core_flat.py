"""The flat memory configuration the core tests use (imported by them as ``core_flat``)."""

from __future__ import annotations

from gem_occ_ros.config import MapperConfig
from gem_occ_ros.hierarchy.config import HierarchyConfig


def FLAT() -> MapperConfig:
    """The flat (one-store) memory: these tests inspect ``m.memory.store`` directly."""
    return MapperConfig(hierarchy=HierarchyConfig(enabled=False))
