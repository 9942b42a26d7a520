"""``gem-occ bench predictor``: ms/frame of the local predictor by mode, image size and thread count."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from gem_occ_ros.errors import InputError
from gem_occ_ros.types import Observation

__all__ = ["add_arguments", "bench", "main"]


def _observation(width: int, height: int, seed: int = 0) -> Observation:
    """A frame with image texture and a room-like depth (a slanted floor below a far wall)."""
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    v = np.arange(height, dtype=np.float32)[:, None]
    fx = 0.9 * width
    floor = 1.3 * fx / np.maximum(v - height / 2, 1e-3)
    depth = np.minimum(np.where(v > height / 2, floor, 4.0), 4.0) * np.ones((1, width), np.float32)
    K = np.array([[fx, 0, width / 2], [0, fx, height / 2], [0, 0, 1]], dtype=np.float64)
    return Observation(stamp=0.0, rgb=rgb, K=K, T_world_cam=np.eye(4), depth=depth.astype(np.float32))


def bench(
    *,
    weights: str = "",
    modes: tuple[str, ...] = ("rgbd", "rgb"),
    sizes: tuple[tuple[int, int], ...] = ((320, 240), (640, 480)),
    threads: tuple[int, ...] = (1, 2),
    frames: int = 30,
    warmup: int = 5,
    channels_last: bool = False,
) -> list[dict]:
    """Time ``predict`` per configuration; returns rows with median and p95 ms/frame."""
    from gem_occ_ros.predictor import PredictorConfig, get_predictor

    rows = []
    for mode in modes:
        for w, h in sizes:
            obs = _observation(w, h)
            for n in threads:
                cfg = PredictorConfig(mode=mode, weights=weights, num_threads=n, channels_last=channels_last)
                pred = get_predictor(cfg)
                for _ in range(warmup):
                    pred.predict(obs)
                times = []
                for _ in range(frames):
                    t0 = time.perf_counter()
                    pred.predict(obs)
                    times.append((time.perf_counter() - t0) * 1000.0)
                rows.append(
                    {
                        "mode": mode,
                        "width": w,
                        "height": h,
                        "threads": n,
                        "median_ms": float(np.median(times)),
                        "p95_ms": float(np.percentile(times, 95)),
                        "frames": frames,
                    }
                )
    return rows


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--weights", default="", help="weights file (default: the shipped weights)")
    parser.add_argument("--frames", type=int, default=30, help="timed frames per configuration")
    parser.add_argument("--warmup", type=int, default=5, help="untimed frames first")
    parser.add_argument("--modes", default="rgbd,rgb", help="comma-separated modes")
    parser.add_argument("--sizes", default="320x240,640x480", help="comma-separated WIDTHxHEIGHT")
    parser.add_argument("--threads", default="1,2", help="comma-separated thread counts")
    parser.add_argument("--channels-last", action="store_true", help="run the network channels-last")
    parser.add_argument("--json", default=None, metavar="PATH", help="also write the rows as JSON here")


def main(args: argparse.Namespace) -> int:
    from gem_occ_ros.predictor.cli_train import parse_size

    modes = tuple(m.strip() for m in args.modes.split(",") if m.strip())
    for m in modes:
        if m not in ("rgbd", "rgb", "oracle"):
            raise InputError(f"--modes: unknown mode {m!r}")
    try:
        threads = tuple(int(t) for t in args.threads.split(","))
    except ValueError as exc:
        raise InputError(f"--threads: expected integers, got {args.threads!r}") from exc
    if args.frames < 1 or args.warmup < 0 or min(threads) < 1:
        raise InputError("--frames and --threads must be at least 1, --warmup at least 0")
    sizes = tuple(parse_size(s) for s in args.sizes.split(","))
    rows = bench(
        weights=args.weights,
        modes=modes,
        sizes=sizes,
        threads=threads,
        frames=args.frames,
        warmup=args.warmup,
        channels_last=args.channels_last,
    )
    print(f"{'mode':<6} {'size':>8} {'threads':>7} {'median ms':>10} {'p95 ms':>8}")
    for r in rows:
        size = f"{r['width']}x{r['height']}"
        print(f"{r['mode']:<6} {size:>8} {r['threads']:>7} {r['median_ms']:>10.1f} {r['p95_ms']:>8.1f}")
    doc = {"benchmark": "predictor", "rows": rows}
    text = json.dumps(doc, indent=2)
    print(text)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(text + "\n")
    return 0
