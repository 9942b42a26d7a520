"""``gem-occ convert KIND SRC OUT``: real RGB-D data (7-Scenes, 3DMatch, Replica, Occ-ScanNet) -> HIOcc."""

from __future__ import annotations

import argparse

__all__ = ["add_arguments", "main"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``gem-occ convert``."""
    from gem_occ_ros.data.rgbd import CONVERTERS

    parser.add_argument("kind", choices=CONVERTERS, help="source layout")
    parser.add_argument("src", help="source folder (or a single Occ-ScanNet .pkl)")
    parser.add_argument("out", help="output HIOcc sequence folder")
    parser.add_argument("--stride", type=int, default=1, help="keep every n-th frame")
    parser.add_argument("--limit", type=int, default=None, help="stop after this many frames")
    parser.add_argument(
        "--transpose",
        choices=("none", "102", "auto"),
        default="none",
        help="Occ-ScanNet target axis order (see docs/hiocc_format.md)",
    )
    parser.add_argument("--overwrite", action="store_true", help="write into a non-empty folder")


def main(args: argparse.Namespace) -> int:
    """Run the conversion."""
    from gem_occ_ros.data.rgbd import convert

    n = convert(
        args.kind,
        args.src,
        args.out,
        stride=args.stride,
        limit=args.limit,
        overwrite=args.overwrite,
        transpose=args.transpose,
    )
    print(f"wrote {args.out}: {n} frames from {args.kind} {args.src}")
    return 0
