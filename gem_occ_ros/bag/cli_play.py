"""``gem-occ play BAG [--rate R] [--loop]``: publish a bag into the live ROS 2 graph."""

from __future__ import annotations

import argparse

from gem_occ_ros.bag.play import Player

__all__ = ["add_arguments", "main"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``gem-occ play``."""
    parser.add_argument("bag", help="rosbag2 folder or .mcap / .db3 file")
    parser.add_argument("--rate", type=float, default=1.0, help="playback speed factor; 0 = as fast as possible")
    parser.add_argument("--loop", action="store_true", help="start again at the end (until Ctrl-C)")
    parser.add_argument("--no-clock", action="store_true", help="do not publish /clock")
    parser.add_argument("--topics", nargs="+", metavar="TOPIC", help="play only these topics")
    parser.add_argument(
        "--wait-for",
        action="append",
        default=[],
        metavar="TOPIC",
        help="wait until TOPIC has a subscriber before starting (repeatable)",
    )
    parser.add_argument(
        "--wait-timeout",
        type=float,
        default=120.0,
        help="seconds to wait for --wait-for topics (a node warms up before it subscribes: ~45 s, cold numba cache)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress line")


def main(args: argparse.Namespace) -> int:
    """Run ``gem-occ play``."""
    import sys

    player = Player(
        args.bag,
        rate=args.rate,
        loop=args.loop,
        clock=not args.no_clock,
        topics=args.topics,
        wait_for=args.wait_for,
        wait_timeout=args.wait_timeout,
        progress=None if args.quiet else sys.stderr,
    )
    report = player.run()
    skipped = f", {len(report.skipped_topics)} topic(s) skipped" if report.skipped_topics else ""
    print(
        f"played {report.total} messages on {len(report.published)} topics, {report.bag_s:.2f} s of bag time "
        f"in {report.wall_s:.2f} s{skipped}"
    )
    return 0
