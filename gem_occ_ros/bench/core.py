"""``gem-occ bench core``: speed and memory of the memory core against OctoMap on the same frames.

Scenes: ``room`` (the analytic room of ``bench.room``, exact depth) or ``sim`` (the simulator's room, when
``gem_occ_ros.data.sim`` is present). For every resolution and pixel stride a fresh Mapper integrates the
same frames; OctoMap (the peer of ``eval.peers.octomap``: ``insertPointCloud`` with the sensor origin, 0.05 m)
integrates the same points (valid depth at that stride, within max range). Prints a table and writes it as JSON.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from gem_occ_ros.bench.room import Frame, default_room, evidence_from_frame, room_sequence
from gem_occ_ros.config import MapperConfig
from gem_occ_ros.errors import InputError
from gem_occ_ros.labels import NUM_CLASSES
from gem_occ_ros.mapper import Mapper
from gem_occ_ros.types import LocalEvidence, Observation

__all__ = ["add_arguments", "main", "run"]

STAGES = ("evidence", "free_space", "match_fuse", "maintenance")
FLOOR = 2


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scene", choices=("room", "sim"), default="room", help="analytic room or simulator room")
    parser.add_argument("--frames", type=int, default=30, help="frames per configuration")
    parser.add_argument("--sizes", default="320x240,640x480", help="comma-separated WxH")
    parser.add_argument("--strides", default="1,2", help="comma-separated pixel strides")
    parser.add_argument("--skip", type=int, default=5, help="first frames left out of the statistics")
    parser.add_argument("--no-octomap", action="store_true", help="skip the OctoMap comparison")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--memory",
        choices=("flat", "hierarchical"),
        default="flat",
        help="memory under test: the flat core (this benchmark's subject) or the hierarchy on top of it",
    )
    parser.add_argument("--json", default="out/bench/core.json", help="where to write the results")


def _frames(scene: str, n: int, w: int, h: int, seed: int) -> list[tuple[LocalEvidence, np.ndarray]]:
    """(evidence, labels) per frame."""
    if scene == "room":
        out = []
        for f in room_sequence(n_frames=n, width=w, height=h):
            out.append((evidence_from_frame(f), f.labels))
        return out
    try:
        from gem_occ_ros.data.sim import iter_frames, make_scene
    except ImportError as exc:
        raise InputError("--scene sim: the simulator (gem_occ_ros.data.sim) is not available") from exc
    out = []
    for sf in iter_frames(make_scene("room", seed), seed, frames=n, width=w, height=h):
        o = sf.observation
        if not isinstance(o, Observation) or o.depth is None or o.semantic is None:
            raise InputError("--scene sim: the simulator gave a frame without depth and labels")
        f = Frame(o.K, o.T_world_cam, o.depth, o.semantic, o.stamp)
        out.append((evidence_from_frame(f), o.semantic))
    return out


def _points(ev: LocalEvidence, stride: int, max_range: float) -> np.ndarray:
    d = ev.depth[::stride, ::stride].astype(np.float64)
    v, u = np.mgrid[0 : ev.depth.shape[0] : stride, 0 : ev.depth.shape[1] : stride]
    ok = np.isfinite(d) & (d > 0) & (d <= max_range)
    z = d[ok]
    K = ev.K
    pc = np.stack([(u[ok] - K[0, 2]) / K[0, 0] * z, (v[ok] - K[1, 2]) / K[1, 1] * z, z], axis=1)
    return pc @ ev.T_world_cam[:3, :3].T + ev.T_world_cam[:3, 3]


def _floor_area(frames: list[tuple[LocalEvidence, np.ndarray]], stride: int, max_range: float) -> float:
    cells: set[tuple[int, int]] = set()
    for ev, labels in frames:
        p = _points(ev, stride, max_range)
        d = ev.depth[::stride, ::stride]
        ok = np.isfinite(d) & (d > 0) & (d <= max_range)
        lab = labels[::stride, ::stride][ok]
        xy = np.unique(np.floor(p[lab == FLOOR, :2] / 0.05).astype(np.int64), axis=0)
        cells.update(map(tuple, xy.tolist()))
    return len(cells) * 0.05 * 0.05


def _stat(values: list[float]) -> dict[str, float]:
    a = np.asarray(values, dtype=np.float64)
    return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95))}


def _octomap(
    frames: list[tuple[LocalEvidence, np.ndarray]], stride: int, max_range: float, skip: int
) -> dict[str, Any]:
    from gem_occ_ros.eval.peers.octomap import OctoMapPeer

    peer = OctoMapPeer(resolution=0.05, max_range=max_range, pixel_stride=stride, discretize=False)
    times = [peer.insert_points(_points(ev, stride, max_range), ev.T_world_cam[:3, 3]) for ev, _ in frames]
    return {"ms": _stat(times[skip:]), "memory_mb": peer.tree.memoryUsage() / 1e6, "nodes": int(peer.tree.size())}


def _gem(
    frames: list[tuple[LocalEvidence, np.ndarray]], stride: int, skip: int, *, memory: str = "flat"
) -> tuple[Mapper, dict[str, Any]]:
    cfg = MapperConfig()
    cfg.mapper.pixel_stride = stride
    cfg.hierarchy.enabled = memory == "hierarchical"
    m = Mapper(cfg)
    per: dict[str, list[float]] = {k: [] for k in (*STAGES, "total")}
    for ev, _ in frames:
        st = m.integrate_evidence([ev])
        for k in per:
            per[k].append(st.ms.get(k, 0.0))
    return m, {k: _stat(v[skip:]) for k, v in per.items()}


def _time(fn: Callable[[], object], repeats: int) -> float:
    fn()
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t) * 1e3)
    return float(np.median(ts))


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Run the benchmark; returns the result dict (also what is written as JSON)."""
    sizes = [tuple(int(x) for x in s.lower().split("x")) for s in args.sizes.split(",") if s]
    strides = [int(s) for s in args.strides.split(",") if s]
    if args.frames <= args.skip:
        raise InputError(f"--frames {args.frames} must exceed --skip {args.skip}")
    max_range = MapperConfig().mapper.max_range
    # Compile (or load the cached) kernels before timing anything.
    warm = _frames("room", 3, 64, 48, 0)
    w0 = Mapper()
    for ev, _ in warm:
        w0.integrate_evidence([ev])
    w0.query_box(np.zeros(3), np.ones(3), 0.1)
    rows = []
    extra: dict[str, Any] = {}
    for w, h in sizes:
        frames = _frames(args.scene, args.frames, w, h, args.seed)
        for s in strides:
            m, gem = _gem(frames, s, args.skip, memory=args.memory)
            row: dict[str, Any] = {"size": f"{w}x{h}", "stride": s, "gem": gem, "gaussians": m.num_gaussians}
            row["bytes_per_gaussian"] = m.stats()["bytes_per_gaussian"]
            row["memory_mb"] = m.memory_bytes() / 1e6
            row["mb_per_m2_floor"] = row["memory_mb"] / max(_floor_area(frames, s, max_range), 1e-9)
            if not args.no_octomap:
                octo = _octomap(frames, s, max_range, args.skip)
                row["octomap"] = octo
                row["ratio"] = gem["total"]["median"] / octo["ms"]["median"]
            rows.append(row)
            if (w, h) == sizes[0] and s == strides[0]:
                rng = np.random.default_rng(args.seed)
                sc = default_room()
                pts = rng.uniform(sc.lo, sc.hi, (10_000, 3))
                c = 0.5 * (sc.lo + sc.hi)
                bmin = c - np.array([3.0, 3.0, 1.5])
                bmax = np.add(bmin, (6.0, 6.0, 3.0))
                extra["query_10k_ms"] = _time(partial(m.query, pts), 7)
                extra["box_ms"] = _time(partial(m.query_box, bmin, bmax, 0.05), 5)
                extra["box_cells"] = 120 * 120 * 60
            print(_row_text(row), flush=True)
    import numba

    return {
        "scene": args.scene,
        "memory": args.memory,
        "frames": args.frames,
        "skip": args.skip,
        "threads": numba.get_num_threads(),
        "classes": NUM_CLASSES,
        "rows": rows,
        **extra,
    }


def _row_text(r: dict[str, Any]) -> str:
    g = r["gem"]
    parts = [f"{r['size']:>8} s{r['stride']}", f"{g['total']['median']:7.1f} / {g['total']['p95']:6.1f}"]
    parts += [f"{g[k]['median']:6.1f}" for k in STAGES]
    parts += [f"{r['gaussians']:8d}", f"{r['bytes_per_gaussian']:4d}", f"{r['mb_per_m2_floor']:6.3f}"]
    if "octomap" in r:
        parts += [f"{r['octomap']['ms']['median']:8.1f}", f"{r['ratio']:5.2f}"]
    return " | ".join(parts)


HEADER = (
    "    size st | total med/p95 (ms) | evid | free | match+fuse | maint | Gaussians | B/G | MB/m2 floor"
    " | OctoMap ms | ratio"
)


def main(args: argparse.Namespace) -> int:
    print(HEADER)
    res = run(args)
    print(f"query 10k points: {res.get('query_10k_ms', float('nan')):.1f} ms")
    print(f"dense box 120x120x60 at 0.05 m: {res.get('box_ms', float('nan')):.1f} ms")
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    print(f"wrote {out}")
    return 0
