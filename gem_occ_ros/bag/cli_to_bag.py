"""``gem-occ to-bag SEQ_DIR OUT``: a HIOcc sequence -> a rosbag2 with the topics of ``gem_occ_node``."""

from __future__ import annotations

import argparse
import time
from collections.abc import Iterator

from gem_occ_ros.bag.convert import write_observations
from gem_occ_ros.bag.sequence import open_sequence, sequence_steps
from gem_occ_ros.types import Observation, ObservationGroup

__all__ = ["add_arguments", "main"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``gem-occ to-bag``."""
    parser.add_argument("seq_dir", help="HIOcc sequence folder")
    parser.add_argument("out", help="bag folder to create (must not exist)")
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap", help="storage plugin (default mcap)")
    parser.add_argument(
        "--depth-encoding", choices=("16UC1", "32FC1"), default="32FC1", help="depth as mm (16UC1) or m (32FC1)"
    )
    parser.add_argument("--no-tf", action="store_true", help="omit /tf and /tf_static (pose topics only)")
    parser.add_argument("--map-frame", default="map", help="frame of poses and of the /tf root")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def main(args: argparse.Namespace) -> int:
    """Run ``gem-occ to-bag``."""
    from tqdm import tqdm

    seq = open_sequence(args.seq_dir)
    t0 = time.perf_counter()
    total = len(seq) if hasattr(seq, "__len__") else None
    with tqdm(total=total, unit="obs", desc="to-bag", disable=args.no_progress, leave=False) as bar:

        def steps() -> Iterator[Observation | ObservationGroup]:
            for step in sequence_steps(seq):
                yield step
                bar.update(len(step) if not hasattr(step, "rgb") else 1)

        summary = write_observations(
            steps(),
            args.out,
            storage=args.storage,
            depth_encoding=args.depth_encoding,
            map_frame=args.map_frame,
            tf=not args.no_tf,
        )
    dt = time.perf_counter() - t0
    print(
        f"wrote {summary.path} ({summary.storage}): {summary.frames} frames, {sum(summary.counts.values())} messages "
        f"on {len(summary.counts)} topics, {summary.bytes / 1e6:.1f} MB in {dt:.1f} s"
    )
    return 0
