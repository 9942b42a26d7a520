"""The simulator data sets of the shipped weights: training seeds, held-out seeds, and their generation.

``python -m gem_occ_ros.predictor.simdata {train,heldout} --out DIR`` writes the sequences with
``gem_occ_ros.data.sim.simulate`` (the same as ``gem-occ sim``), so the model card's data is reproducible.
Held-out seeds (>= 1000) never overlap the training seeds (< 1000).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

__all__ = ["HELDOUT", "TRAIN", "SimSpec", "describe", "simulate", "test_frames"]

SimSpec = dict
"""``{"scene": "room"|"building", "seed": int, "floors": 1|2, "frames": int, "noise": str}``."""


def _train_specs(n_room: int = 30, n_building: int = 30, frames: int = 40) -> list[SimSpec]:
    specs = [{"scene": "room", "seed": s, "floors": 1, "frames": frames, "noise": "mild"} for s in range(n_room)]
    specs += [
        {"scene": "building", "seed": s, "floors": 2 if s % 3 == 2 else 1, "frames": frames, "noise": "mild"}
        for s in range(n_building)
    ]
    return specs


TRAIN: list[SimSpec] = _train_specs()
"""Training set: rooms 0..29 and buildings 0..29 (every third with two storeys), 40 frames each, mild noise."""

HELDOUT: list[SimSpec] = [
    {"scene": "room", "seed": 1000, "floors": 1, "frames": 30, "noise": "none"},
    {"scene": "room", "seed": 1001, "floors": 1, "frames": 30, "noise": "none"},
    {"scene": "building", "seed": 1000, "floors": 1, "frames": 30, "noise": "none"},
    {"scene": "building", "seed": 1001, "floors": 2, "frames": 30, "noise": "none"},
]
"""Held-out set: seeds never trained on, clean labels and depth (the RGB keeps its sensor noise)."""


def describe(specs: Sequence[SimSpec]) -> str:
    """One line summarising a list of specs."""
    by: dict[tuple, list[int]] = {}
    for s in specs:
        by.setdefault((s["scene"], s["frames"], s["noise"]), []).append(int(s["seed"]))
    parts = []
    for (scene, frames, noise), seeds in by.items():
        rng = f"{min(seeds)}..{max(seeds)}" if seeds == list(range(min(seeds), max(seeds) + 1)) else str(seeds)
        parts.append(f"{scene} seeds {rng} ({frames} frames each, noise {noise})")
    return "; ".join(parts) + " — 320x240 ScanNet-like intrinsics, simulator trajectory"


def simulate(specs: Sequence[SimSpec], out: str | Path, *, progress: bool = False) -> list[Path]:
    """Write one sequence per spec under ``out`` (existing complete sequences are kept); returns the folders."""
    from gem_occ_ros.data.sim import simulate as sim

    out = Path(out)
    dirs = []
    for i, s in enumerate(specs):
        d = out / f"{s['scene']}{s['floors']}_{s['seed']}"
        if not (d / "meta.json").is_file():
            t0 = time.perf_counter()
            sim(
                s["scene"],
                int(s["seed"]),
                out=d,
                frames=int(s["frames"]),
                width=320,
                height=240,
                noise=s["noise"],
                floors=int(s["floors"]),
                targets=False,
                picture=False,
                overwrite=True,
            )
            if progress:
                print(f"[{i + 1}/{len(specs)}] {d} {time.perf_counter() - t0:.1f} s", flush=True)
        dirs.append(d)
    return dirs


def test_frames() -> list:
    """Two held-out observations (first frame of held-out room 1000 and building 1000), rendered in memory.

    The shipped weights' figures on exactly these frames are recorded in their metadata, and a test
    checks that loading and inference reproduce them.
    """
    from gem_occ_ros.data.sim import iter_frames, make_scene

    out = []
    for spec in (HELDOUT[0], HELDOUT[2]):
        scene = make_scene(spec["scene"], int(spec["seed"]), floors=int(spec["floors"]))
        frames = iter_frames(scene, int(spec["seed"]), frames=int(spec["frames"]), noise=spec["noise"])
        out.append(next(iter(frames)).observation)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("which", choices=("train", "heldout"))
    p.add_argument("--out", required=True)
    a = p.parse_args(argv)
    simulate(TRAIN if a.which == "train" else HELDOUT, a.out, progress=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
