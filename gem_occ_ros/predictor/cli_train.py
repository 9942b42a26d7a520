"""``gem-occ train``: train the local predictor on HIOcc sequences and write a weights file."""

from __future__ import annotations

import argparse
import json
import platform
import shlex
import sys
import time
from pathlib import Path

from gem_occ_ros.errors import InputError

__all__ = ["add_arguments", "main", "parse_size"]


def parse_size(text: str) -> tuple[int, int]:
    """``"160x120"`` -> (160, 120)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError as exc:
        raise InputError(f"size {text!r}: expected WIDTHxHEIGHT, e.g. 160x120") from exc
    if w < 32 or h < 32:
        raise InputError(f"size {text!r}: at least 32x32")
    return w, h


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", nargs="+", required=True, metavar="DIR", help="HIOcc sequences (or folders of them)")
    parser.add_argument("--val", nargs="*", default=[], metavar="DIR", help="held-out sequences, scored every epoch")
    parser.add_argument("--out", required=True, metavar="WEIGHTS", help="weights file to write (.pt)")
    parser.add_argument("--size", default="160x120", help="network input WIDTHxHEIGHT (default 160x120)")
    parser.add_argument("--stride", type=int, default=1, help="use every n-th frame of each sequence")
    parser.add_argument("--epochs", type=int, default=20)
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--lr", type=float, default=2e-3)
    parser.add_argument("--seed", type=int, default=0, help="seed of initialisation, shuffling and augmentation")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (keep 1 on a shared machine)")
    parser.add_argument("--checkpoint", default=None, help="checkpoint file (default WEIGHTS.ckpt)")
    parser.add_argument("--resume", action="store_true", help="continue from the checkpoint if there is one")
    parser.add_argument("--no-augment", action="store_true", help="no colour jitter, flips or zoom")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def main(args: argparse.Namespace) -> int:
    import torch

    from gem_occ_ros.predictor.dataset import load_sequences
    from gem_occ_ros.predictor.train import TrainOptions, train

    torch.set_num_threads(max(1, args.threads))
    size = parse_size(args.size)
    if args.stride < 1 or args.epochs < 1 or args.batch_size < 1:
        raise InputError("--stride, --epochs and --batch-size must be at least 1")
    t0 = time.time()
    frames = load_sequences(args.data, size=size, stride=args.stride, progress=not args.no_progress)
    val = load_sequences(args.val, size=size, stride=args.stride) if args.val else None
    print(f"train: {len(frames)} frames at {size[0]}x{size[1]}" + (f", {len(val)} held-out" if val else ""))
    opts = TrainOptions(
        epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, seed=args.seed, augment=not args.no_augment
    )
    meta = {
        "command": "gem-occ " + " ".join(shlex.quote(a) for a in sys.argv[1:]),
        "data": [str(Path(d)) for d in args.data],
        "val": [str(Path(d)) for d in args.val],
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "torch": str(torch.__version__),
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "threads": args.threads,
    }
    result = train(
        frames,
        out=args.out,
        opts=opts,
        val=val,
        checkpoint=args.checkpoint,
        resume=args.resume,
        progress=not args.no_progress,
        meta=meta,
    )
    last = result.history[-1] if result.history else {}
    print(
        json.dumps(
            {
                "weights": str(result.weights),
                "steps": result.steps,
                "train_seconds": round(result.seconds, 1),
                "wall_seconds": round(time.time() - t0, 1),
                "last_epoch": last,
            },
            indent=2,
        )
    )
    return 0
