"""The ``gem-occ`` command line: one entry point, sub-commands living next to the code they drive.

Each command module exposes ``add_arguments(parser)`` and ``main(args) -> int``. A name with a space
(``"bench core"``) becomes a nested sub-command. Errors derived from GemOccError become a one-line
message on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from typing import Protocol, cast

from gem_occ_ros.errors import GemOccError

__all__ = ["COMMANDS", "main"]

COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("gem_occ_ros.demo", "The main job end to end: simulate, bag, replay over ROS 2, query, metrics"),
    "sim": ("gem_occ_ros.data.cli_sim", "Write a synthetic HIOcc sequence"),
    "convert": ("gem_occ_ros.data.cli_convert", "Convert real RGB-D data (7-Scenes, Replica, Occ-ScanNet) to HIOcc"),
    "to-bag": ("gem_occ_ros.bag.cli_to_bag", "HIOcc sequence -> rosbag2 (mcap or sqlite3)"),
    "realsense-bag": ("gem_occ_ros.bag.cli_realsense", "Posed RGB-D frames -> a RealSense-style rosbag2"),
    "replay": ("gem_occ_ros.bag.cli_replay", "Run the node's pipeline offline on a bag or sequence"),
    "play": ("gem_occ_ros.bag.cli_play", "Publish a bag into the live ROS 2 graph"),
    "train": ("gem_occ_ros.predictor.cli_train", "Train the local predictor on HIOcc sequences"),
    "view": ("gem_occ_ros.viz.cli_view", "Render a saved map to a PNG"),
    "warm-up": ("gem_occ_ros.pipeline.cli_warm_up", "Compile the mapping kernels ahead of the first node start"),
    "eval predictor": ("gem_occ_ros.predictor.cli_eval", "Held-out quality of the local predictor"),
    "eval map": ("gem_occ_ros.eval.cli", "Score a saved map against a sequence's surface ground truth"),
    "bench core": ("gem_occ_ros.bench.core", "Speed and memory of the memory core vs OctoMap"),
    "bench predictor": ("gem_occ_ros.bench.predictor", "Speed of the local predictor"),
    "bench node": ("gem_occ_ros.bench.node", "End-to-end node rate over ROS 2"),
    "bench building": ("gem_occ_ros.bench.building", "Hierarchical vs flat memory on simulated buildings"),
    "bench suite": ("gem_occ_ros.bench.suite", "GEM-Occ vs baselines, ablations, OctoMap and Open3D on fixed seeds"),
    "bench quality": ("gem_occ_ros.bench.quality", "Free accuracy, 7-Scenes depth consistency, floor IoU vs peers"),
}


class _Command(Protocol):
    """What a command module exposes."""

    def add_arguments(self, parser: argparse.ArgumentParser) -> None: ...

    def main(self, args: argparse.Namespace) -> int: ...


def _modules() -> dict[str, _Command]:
    """Every registered command's module; a registration whose module cannot be imported is an error."""
    mods: dict[str, _Command] = {}
    for name, (module, _help) in COMMANDS.items():
        try:
            mod = importlib.import_module(module)
        except ImportError as exc:
            raise ImportError(f"gem-occ {name}: its module {module} cannot be imported: {exc}") from exc
        mods[name] = cast(_Command, mod)
    return mods


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every registered sub-command (ImportError if a command's module is missing)."""
    parser = argparse.ArgumentParser(prog="gem-occ", description="GEM-Occ semantic occupancy mapping")
    top = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    groups: dict[str, argparse._SubParsersAction] = {}
    for name, module in _modules().items():
        help_text = COMMANDS[name][1]
        if " " in name:
            group, sub = name.split(" ", 1)
            if group not in groups:
                gp = top.add_parser(group, help=f"{group} sub-commands")
                groups[group] = gp.add_subparsers(dest="subcommand", required=True, metavar="WHAT")
            p = groups[group].add_parser(sub, help=help_text, description=help_text)
        else:
            p = top.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(p)
        p.set_defaults(_main=module.main)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``gem-occ``."""
    args = build_parser().parse_args(argv)
    try:
        return int(args._main(args) or 0)
    except GemOccError as exc:
        print(f"gem-occ {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"gem-occ {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
