"""gem_occ_ros: GEM-Occ online semantic Gaussian occupancy mapping (core API importable without ROS)."""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

from gem_occ_ros.kernel_cache import prepare as _kernel_cache_dir

# OpenMP runtimes read their wait policy once, when the library loads (numba's omp pool at the first parallel
# kernel, torch's bundled libgomp at `import torch`), so it is set here, before either can load. The default
# (active) policy makes idle worker threads spin after every parallel region; on a shared 2-core machine they
# steal the core the next region (or a DDS / torch thread) needs, and 2 threads integrate slower than 1 under
# load (docs/benchmarks-core.md). setdefault: an explicit setting by the user wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
# Before numba loads too: its disk cache goes to a folder per version of the core's source
# (gem_occ_ros/kernel_cache.py says why).
os.environ.setdefault("NUMBA_CACHE_DIR", _kernel_cache_dir())

from gem_occ_ros.types import LocalEvidence, Observation, ObservationGroup, QueryResult

if TYPE_CHECKING:
    from gem_occ_ros.config import MapperConfig
    from gem_occ_ros.mapper import Mapper, load_map

__all__ = ["LocalEvidence", "Mapper", "MapperConfig", "Observation", "ObservationGroup", "QueryResult", "load_map"]
__version__ = "0.1.0"

_LAZY = {
    "MapperConfig": ("gem_occ_ros.config", "MapperConfig"),
    "Mapper": ("gem_occ_ros.mapper", "Mapper"),
    "load_map": ("gem_occ_ros.mapper", "load_map"),
}


def __getattr__(name: str) -> Any:
    # Lazy so that `import gem_occ_ros.labels` stays light (no numba/torch at import).
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        return getattr(importlib.import_module(module), attr)
    raise AttributeError(f"module 'gem_occ_ros' has no attribute {name!r}")
