"""``gem-occ warm-up``: compile the mapping kernels into numba's disk cache before the first node start.

The kernels compile on their first call in a process and are then loaded from the cache (``cache=True``), so
only the first process after an install pays for compiling them. ``make venv`` runs this command, which takes
that cost at install time: the node, the replay and the tests then start with the kernels loaded. The warm-up
is the node's own (:mod:`gem_occ_ros.pipeline.warm_up`), run for the hierarchical and the flat memory.
"""

from __future__ import annotations

import argparse
import time

__all__ = ["add_arguments", "main"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """No options: the warm-up is fixed (it compiles for the array types every configuration uses)."""
    del parser


def main(args: argparse.Namespace) -> int:
    """Run the warm-up of both memories with the oracle predictor; prints the seconds each took."""
    del args
    t_import = time.perf_counter()
    # Imported here: importing the core loads numba and its cached kernels, which is part of what is timed.
    from gem_occ_ros.config import MapperConfig
    from gem_occ_ros.mapper import Mapper
    from gem_occ_ros.pipeline.warm_up import run_warm_up
    from gem_occ_ros.predictor.oracle import OraclePredictor

    print(f"gem-occ warm-up: imports {time.perf_counter() - t_import:.1f} s", flush=True)
    for name, hierarchical in (("hierarchical", True), ("flat", False)):
        cfg = MapperConfig()
        cfg.hierarchy.enabled = hierarchical
        t0 = time.perf_counter()
        run_warm_up(Mapper(cfg, predictor=OraclePredictor(cfg.predictor)), cfg)
        print(f"gem-occ warm-up: {name} memory {time.perf_counter() - t0:.1f} s", flush=True)
    return 0
