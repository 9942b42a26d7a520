"""``gem-occ view MAP --out PNG``: picture of a saved map (top-down semantics and a horizontal slice)."""

from __future__ import annotations

import argparse

__all__ = ["add_arguments", "main"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``gem-occ view``."""
    parser.add_argument("map", help="saved map (.gemocc)")
    parser.add_argument("--out", required=True, help="PNG to write")
    parser.add_argument("--voxel", type=float, default=0.05, help="sampling resolution (m)")
    parser.add_argument("--slice-z", type=float, default=None, help="height of the slice (default: floor + 1 m)")


def main(args: argparse.Namespace) -> int:
    """Run ``gem-occ view``."""
    from gem_occ_ros.mapper import load_map
    from gem_occ_ros.viz.map_picture import render_map_picture

    mapper = load_map(args.map)
    out = render_map_picture(mapper, args.out, voxel=args.voxel, slice_z=args.slice_z, title=str(args.map))
    print(f"wrote {out}")
    return 0
