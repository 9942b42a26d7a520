"""``gem-occ eval predictor``: held-out depth AbsRel, delta<1.25, semantic pixel mIoU and ECE of the network."""

from __future__ import annotations

import argparse
import json
import math
import tempfile
from pathlib import Path

from gem_occ_ros.errors import DataError

__all__ = ["add_arguments", "format_summary", "main"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--data",
        nargs="*",
        default=None,
        metavar="DIR",
        help="held-out HIOcc sequences (default: re-simulate the held-out seeds named in the weights' metadata)",
    )
    parser.add_argument("--weights", default="", help="weights file (default: the shipped weights)")
    parser.add_argument("--stride", type=int, default=1, help="use every n-th frame")
    parser.add_argument("--threads", type=int, default=2, help="torch threads")
    parser.add_argument("--json", default=None, metavar="PATH", help="also write the figures as JSON here")


def format_summary(s: dict) -> str:
    """The figures as a short table."""

    def f(v: float) -> str:
        return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.3f}"

    lines = [
        f"frames            {s['frames']}",
        f"depth AbsRel      {f(s['abs_rel'])}   (rgb mode, lower is better)",
        f"depth delta<1.25  {f(s['delta1'])}",
        f"semantic mIoU     {f(s['miou'])}   (pixel, classes present in ground truth)",
        f"pixel accuracy    {f(s['pixel_acc'])}",
        f"ECE semantic      {f(s['ece_sem'])}   (15 bins; confidence of the rgbd mode)",
        f"ECE depth         {f(s['ece_geo'])}",
        "per-class IoU     " + ", ".join(f"{k} {v:.2f}" for k, v in s["iou"].items()),
    ]
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    from gem_occ_ros.predictor.config import PredictorConfig
    from gem_occ_ros.predictor.dataset import iter_observations
    from gem_occ_ros.predictor.evaluate import evaluate
    from gem_occ_ros.predictor.network_predictor import NetworkPredictor

    pred = NetworkPredictor(PredictorConfig(mode="rgb", weights=args.weights, num_threads=args.threads))
    if args.data:
        dirs = [Path(d) for d in args.data]
        for d in dirs:
            if not d.is_dir():
                raise DataError(f"{d}: not a directory")
        summary = evaluate(pred, iter_observations(dirs, stride=max(1, args.stride)))
    else:
        heldout = pred.meta.get("heldout")
        if not heldout:
            raise DataError(f"{pred.weights_path}: names no held-out seeds; pass --data DIR")
        from gem_occ_ros.predictor.simdata import simulate

        with tempfile.TemporaryDirectory(prefix="gemocc_heldout_") as tmp:
            dirs = simulate(heldout, Path(tmp))
            summary = evaluate(pred, iter_observations(dirs, stride=max(1, args.stride)))
    summary["weights"] = str(pred.weights_path)
    print(format_summary(summary))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(summary, indent=2) + "\n")
    return 0
