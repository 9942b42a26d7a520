"""gem_occ_ros: GEM-Occ online semantic Gaussian occupancy mapping (core API importable without ROS)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from gem_occ_ros.types import LocalEvidence, Observation, ObservationGroup, QueryResult

if TYPE_CHECKING:
    from gem_occ_ros.config import MapperConfig
    from gem_occ_ros.core.mapper import Mapper, load_map

__all__ = ["LocalEvidence", "Mapper", "MapperConfig", "Observation", "ObservationGroup", "QueryResult", "load_map"]
__version__ = "0.1.0"

_LAZY = {
    "MapperConfig": ("gem_occ_ros.config", "MapperConfig"),
    "Mapper": ("gem_occ_ros.core.mapper", "Mapper"),
    "load_map": ("gem_occ_ros.core.mapper", "load_map"),
}


def __getattr__(name: str) -> Any:
    # Lazy so that `import gem_occ_ros.labels` stays light (no numba/torch at import).
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        return getattr(importlib.import_module(module), attr)
    raise AttributeError(f"module 'gem_occ_ros' has no attribute {name!r}")
