"""``gem-occ sim``: write a synthetic HIOcc sequence and print its timings."""

from __future__ import annotations

import argparse
import json

__all__ = ["add_arguments", "main"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``gem-occ sim``."""
    parser.add_argument("--scene", choices=("room", "building"), default="room", help="scene type")
    parser.add_argument("--seed", type=int, default=0, help="random seed (scene, path and noise)")
    parser.add_argument("--out", required=True, help="output sequence folder")
    parser.add_argument("--frames", type=int, default=None, help="viewpoints (default 300, or 40 panoramas)")
    parser.add_argument("--width", type=int, default=320, help="perspective image width (320 or 640)")
    parser.add_argument("--height", type=int, default=240, help="perspective image height (240 or 480)")
    parser.add_argument("--pano", action="store_true", help="panoramic viewpoints of 6 cube-face sub-cameras")
    parser.add_argument("--pano-size", type=int, default=256, help="cube-face image side (px)")
    parser.add_argument("--floors", type=int, choices=(1, 2), default=1, help="storeys of a building")
    parser.add_argument(
        "--rooms-per-side",
        type=int,
        default=None,
        help="rooms on each side of a building's corridor, 2..12 (default: 2 or 3, from the seed)",
    )
    parser.add_argument(
        "--noise",
        nargs="?",
        const="mild",
        default="none",
        choices=("none", "mild", "strong"),
        help="sensor noise (depth, missing depth, labels, pose); bare --noise means mild",
    )
    parser.add_argument("--no-targets", action="store_true", help="do not write per-viewpoint targets")
    parser.add_argument("--target-stride", type=int, default=None, help="target every n-th viewpoint")
    parser.add_argument("--gt-voxel", type=float, default=0.05, help="voxel size of the stored scene GT (m)")
    parser.add_argument("--no-picture", action="store_true", help="do not write overview.png")
    parser.add_argument("--picture", action="store_true", help="write overview.png (default)")
    parser.add_argument("--overwrite", action="store_true", help="write into a non-empty folder")


def main(args: argparse.Namespace) -> int:
    """Run the simulator."""
    from gem_occ_ros.data.sim import simulate

    root = simulate(
        args.scene,
        args.seed,
        out=args.out,
        frames=args.frames,
        width=args.width,
        height=args.height,
        pano=args.pano,
        pano_size=args.pano_size,
        noise=args.noise,
        floors=args.floors,
        rooms_per_side=args.rooms_per_side,
        targets=not args.no_targets,
        target_stride=args.target_stride,
        gt_voxel=args.gt_voxel,
        picture=not args.no_picture,
        overwrite=args.overwrite,
        progress=True,
    )
    st = json.loads((root / "meta.json").read_text())["sim_stats"]
    kind = "panoramas" if args.pano else f"{args.width}x{args.height} frames"
    print(
        f"wrote {root}: {st['frames']} {kind} ({st['images']} images); "
        f"rendering {st['render_fps']:.1f} frames/s, end to end {st['total_fps']:.1f} frames/s "
        f"(render {st['render_s']:.1f} s, targets {st['target_s']:.1f} s, writing {st['write_s']:.1f} s, "
        f"total {st['total_s']:.1f} s)"
    )
    return 0
