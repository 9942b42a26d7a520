"""``gem-occ realsense-bag SRC OUT``: 7-Scenes / 3DMatch frames -> a RealSense-style rosbag2.

The bag holds JPEG CompressedImage colour, 16UC1 millimetre depth, camera_info and the pose only as a TF chain
``world -> base_link -> camera_color_optical_frame`` (see :mod:`gem_occ_ros.bag.realsense`).
"""

from __future__ import annotations

import argparse
import time

__all__ = ["add_arguments", "main"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the RealSense-style bag writer."""
    parser.add_argument("src", help="7-Scenes / 3DMatch folder (frame-XXXXXX.color.jpg, .depth.png, .pose.txt)")
    parser.add_argument("out", help="bag folder to create (must not exist)")
    parser.add_argument("--stride", type=int, default=1, help="keep every n-th frame")
    parser.add_argument("--limit", type=int, default=None, help="stop after this many frames")
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap", help="storage plugin (default mcap)")
    parser.add_argument("--map-frame", default="world", help="root frame of /tf (default world)")


def main(args: argparse.Namespace) -> int:
    """Write the bag and print what it holds."""
    from gem_occ_ros.bag.realsense import seven_scenes_to_realsense

    t0 = time.perf_counter()
    summary = seven_scenes_to_realsense(
        args.src, args.out, stride=args.stride, limit=args.limit, storage=args.storage, map_frame=args.map_frame
    )
    topics = ", ".join(f"{t} ({n})" for t, n in sorted(summary.counts.items()))
    print(
        f"wrote {summary.path} ({summary.storage}): {summary.frames} frames, {summary.bytes / 1e6:.1f} MB "
        f"in {time.perf_counter() - t0:.1f} s; topics: {topics}"
    )
    return 0
