"""``gem-occ demo`` (``make demo``): the main job end to end over real DDS on this machine.

simulate a multi-room HIOcc sequence -> MCAP rosbag2 -> ``gem_occ_node`` (subprocess, config/gem_occ.yaml)
<- ``gem-occ play`` (subprocess) -> query_occupancy (points and a box) -> save_map -> IoU / mIoU against
the simulator's ground truth -> table, ``summary.json`` and ``map.png`` under ``out/demo/``.

Every process it starts runs with localhost-only discovery, the repo's Fast DDS profile and a ROS_DOMAIN_ID
of the demo's own. Parts of the project that are not installed are reported as MISSING.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from gem_occ_ros.errors import DataError

__all__ = ["add_arguments", "main", "run_demo"]

_PKG = Path(__file__).resolve().parent
_REPO = _PKG.parent
_SHARE = Path(sys.prefix) / "share" / "gem_occ_ros" / "config"
_ROS_VARS = ("ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTRTPS_DEFAULT_PROFILES_FILE", "ROS_DOMAIN_ID")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``gem-occ demo``."""
    parser.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    parser.add_argument("--scene", choices=("room", "building"), default="building", help="simulated scene")
    parser.add_argument("--seed", type=int, default=0, help="simulator seed")
    parser.add_argument("--frames", type=int, default=150, help="frames to simulate (default 150 = 15 s at 10 Hz)")
    parser.add_argument("--width", type=int, default=320, help="image width")
    parser.add_argument("--height", type=int, default=240, help="image height")
    parser.add_argument("--rate", type=float, default=1.0, help="bag playback rate")
    parser.add_argument("--config", default=None, help="parameters file (default config/gem_occ.yaml)")


def _config_file(arg: str | None) -> Path:
    if arg:
        return Path(arg)
    for cand in (
        _REPO / "config" / "gem_occ.yaml",
        Path(sys.prefix) / "share" / "gem_occ_ros" / "config" / "gem_occ.yaml",
    ):
        if cand.is_file():
            return cand
    raise DataError("config/gem_occ.yaml not found (pass --config)")


def _profile() -> Path:
    for cand in (
        _REPO / "config" / "fastdds_localhost.xml",
        Path(sys.prefix) / "share/gem_occ_ros/config/fastdds_localhost.xml",
    ):
        if cand.is_file():
            return cand
    raise DataError("config/fastdds_localhost.xml not found")


def ros_environment(domain_id: int | None = None) -> dict[str, str]:
    """Environment of every demo process: localhost only, the repo's DDS profile, the demo's own domain."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(_profile())
    env["ROS_DOMAIN_ID"] = str(domain_id if domain_id is not None else 120 + os.getpid() % 80)
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env["PYTHONUNBUFFERED"] = "1"
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(_REPO), env.get("PYTHONPATH", "")) if p)
    return env


def _missing() -> list[str]:
    need = {
        "simulator": "gem_occ_ros.data.sim",
        "sequence format": "gem_occ_ros.data.sequence",
        "memory core": "gem_occ_ros.core.mapper",
        "pipeline": "gem_occ_ros.pipeline",
        "node": "gem_occ_ros.ros.node",
        "node client": "gem_occ_ros.ros.client",
        "rclpy": "rclpy",
    }
    out = []
    for what, mod in need.items():
        try:
            found = importlib.util.find_spec(mod) is not None
        except ModuleNotFoundError:
            found = False
        if not found:
            out.append(f"{what} ({mod})")
    return out


class _Steps:
    """Prints one line per step with its wall time."""

    def __init__(self) -> None:
        self.times: dict[str, float] = {}
        self._t0 = time.perf_counter()

    def __call__(self, name: str) -> _Steps:
        self._name = name
        print(f"[demo] {name} ...", flush=True)
        return self

    def __enter__(self) -> _Steps:
        self._t = time.perf_counter()
        return self

    def __exit__(self, exc_type: Any, *_: Any) -> None:
        dt = time.perf_counter() - self._t
        self.times[self._name] = dt
        if exc_type is None:
            print(f"[demo] {self._name}: {dt:.1f} s", flush=True)

    @property
    def total(self) -> float:
        return time.perf_counter() - self._t0


def _stop(proc: subprocess.Popen, timeout: float = 20.0) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return int(proc.returncode)


def _sample_points(gt: Any, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Up to ``n`` voxel centres of the GT, half occupied, half free; and their GT labels."""
    labels = gt.labels
    occ = np.flatnonzero((labels >= 1) & (labels <= 11))
    free = np.flatnonzero(labels == 0)
    pick = np.concatenate([rng.choice(a, min(len(a), n // 2), replace=False) for a in (occ, free) if len(a)])
    idx = np.stack(np.unravel_index(pick, labels.shape), axis=1)
    centres = gt.grid.origin_array + (idx + 0.5) * gt.grid.voxel_size
    return centres, labels.reshape(-1)[pick]


def run_demo(args: argparse.Namespace) -> dict[str, Any]:
    """Run every step; returns the summary (also written to ``out/summary.json``)."""
    missing = _missing()
    if missing:
        print("[demo] MISSING parts of the project (the demo cannot run end to end yet):")
        for m in missing:
            print(f"[demo]   - {m}")
        raise DataError(f"demo: missing {', '.join(missing)}")
    env = ros_environment()
    os.environ.update(
        {k: env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTRTPS_DEFAULT_PROFILES_FILE", "ROS_DOMAIN_ID")}
    )
    os.environ.setdefault("RMW_IMPLEMENTATION", env["RMW_IMPLEMENTATION"])

    from gem_occ_ros.bag.convert import write_observations
    from gem_occ_ros.bag.metrics import map_metrics
    from gem_occ_ros.bag.sequence import open_sequence, sequence_steps
    from gem_occ_ros.config import MapperConfig
    from gem_occ_ros.core.mapper import load_map
    from gem_occ_ros.data.sim import simulate
    from gem_occ_ros.viz.map_picture import render_map_picture

    out = Path(args.out).resolve()
    for sub in ("sequence", "bag", "maps"):
        shutil.rmtree(out / sub, ignore_errors=True)
    out.mkdir(parents=True, exist_ok=True)
    config = _config_file(args.config)
    cfg = MapperConfig.from_yaml(config)
    step = _Steps()
    print(f"[demo] ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, localhost only, config {config}")

    with step(f"simulate a {args.scene} ({args.frames} frames, {args.width}x{args.height})"):
        seq_dir = simulate(
            args.scene,
            args.seed,
            out=out / "sequence",
            frames=args.frames,
            width=args.width,
            height=args.height,
            targets=False,
            picture=False,
            overwrite=True,
        )
        seq = open_sequence(seq_dir)
        gt = seq.scene_gt()
    with step("write the MCAP rosbag2"):
        bag = write_observations(sequence_steps(seq), out / "bag", storage="mcap")
        print(f"[demo]   {bag.frames} frames, {sum(bag.counts.values())} messages, {bag.bytes / 1e6:.1f} MB")

    node_log = (out / "node.log").open("w")
    node_cmd = [
        sys.executable, "-m", "gem_occ_ros.ros.node", "--ros-args", "--params-file", str(config),
        "-p", f"map_dir:={out / 'maps'}",
    ]  # fmt: skip
    (out / "maps").mkdir(parents=True, exist_ok=True)
    node = subprocess.Popen(node_cmd, env=env, stdout=node_log, stderr=subprocess.STDOUT)
    summary: dict[str, Any] = {"frames": bag.frames, "bag": str(out / "bag"), "sequence": str(seq_dir)}
    import rclpy

    from gem_occ_ros.ros.client import GemOccClient

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    client = None
    try:
        client = GemOccClient(list(cfg.cameras), context=ctx)
        with step("start gem_occ_node"):
            client.wait_for_node(timeout=60.0)
        with step(f"play the bag over ROS 2 (rate {args.rate:g})"):
            image_topic = f"/{cfg.cameras[0]}/image"
            play_cmd = [sys.executable, "-m", "gem_occ_ros.cli", "play", str(out / "bag"), "--rate", str(args.rate),
                        "--wait-for", image_topic]  # fmt: skip
            t_play = time.perf_counter()
            played = subprocess.run(play_cmd, env=env, capture_output=False, stdout=subprocess.PIPE, text=True)
            play_s = time.perf_counter() - t_play
            if played.returncode != 0:
                raise DataError(f"gem-occ play failed with exit status {played.returncode}")
            print(f"[demo]   {played.stdout.strip()}")
        with step("wait for the node to finish integrating"):
            deadline = time.monotonic() + 60.0
            while time.monotonic() < deadline:
                time.sleep(0.5)
                d = client.diagnostics
                synced, done = client.diag("frames_synced", -1), client.diag("integrated") + client.diag("dropped")
                if d and client.diag("queue_length") == 0 and done >= synced >= 0 and synced > 0:
                    time.sleep(1.2)  # one more diagnostics period: the last frame in flight is counted
                    break
        diag = dict(client.diagnostics)
        rng = np.random.default_rng(0)
        with step("query the map through gem_occ/query_occupancy"):
            pts, gt_lab = _sample_points(gt, 2000, rng)
            t = time.perf_counter()
            res = client.query_points(pts)
            q_points_ms = (time.perf_counter() - t) * 1e3
            if not res.success:
                raise DataError(f"query_occupancy (points) failed: {res.message}")
            state = np.asarray(res.state, np.uint8)
            known = state != 0
            gt_occ = (gt_lab >= 1) & (gt_lab <= 11)
            point_acc = float(np.mean((state[known] == 2) == gt_occ[known])) if known.any() else float("nan")
            centre = np.asarray(seq.poses()[len(seq) // 2][:3, 3])
            lo, hi = centre - np.array([1.5, 1.5, 1.0]), centre + np.array([1.5, 1.5, 1.0])
            t = time.perf_counter()
            box = client.query_box(lo, hi, 0.05)
            q_box_ms = (time.perf_counter() - t) * 1e3
            if not box.success:
                raise DataError(f"query_occupancy (box) failed: {box.message}")
            box_cells = int(np.prod(box.grid_shape))
        with step("save the map through gem_occ/save_map"):
            saved = client.save("demo.gemocc")
            if not saved.success:
                raise DataError(f"save_map failed: {saved.message}")
    finally:
        if client is not None:
            client.close()
        rclpy.try_shutdown(context=ctx)
        node_rc = _stop(node)
        node_log.close()
    map_path = out / "maps" / "demo.gemocc"
    with step("metrics against the simulator's ground truth, picture"):
        mapper = load_map(map_path)
        metrics = map_metrics(mapper, gt, sequence=seq)
        png = render_map_picture(mapper, out / "map.png", title=f"gem-occ demo: {seq.scene_id}")
    stamps = [float(fr.get("stamp", i)) for i, fr in enumerate(seq.meta.get("frames", []))]
    span = (max(stamps) - min(stamps)) / args.rate if len(stamps) > 1 and args.rate > 0 else 0.0
    input_hz = (len(stamps) - 1) / span if span > 0 else 0.0
    integ_ms = float(diag.get("integrate_ms_mean", "nan"))
    summary.update(
        {
            "input_hz": input_hz,
            "integrated": int(float(diag.get("integrated", 0))),
            "integrate_hz": 1e3 / integ_ms if integ_ms > 0 else None,
            "integrated_per_s": float(diag.get("integrated", 0)) / play_s if play_s > 0 else None,
            "play_s": play_s,
            "dropped": int(float(diag.get("dropped", 0))),
            "gaussians": int(mapper.num_gaussians),
            "mb": mapper.memory_bytes() / 1e6,
            "query_points_ms": q_points_ms,
            "query_points": len(pts),
            "query_point_accuracy": point_acc,
            "query_box_ms": q_box_ms,
            "query_box_cells": box_cells,
            "iou": metrics.get("iou"),
            "miou": metrics.get("miou"),
            "iou_observed": metrics.get("observed", {}).get("iou"),
            "miou_observed": metrics.get("observed", {}).get("miou"),
            "metrics": metrics,
            "node_exit": node_rc,
            "steps_s": step.times,
            "wall_s": step.total,
            "map": str(map_path),
            "picture": str(png),
        }
    )
    (out / "summary.json").write_text(json.dumps(_json_safe(summary), indent=2) + "\n")
    _print_table(summary)
    print(f"[demo] files under {out}:")
    for name in ("summary.json", "map.png", "maps/demo.gemocc", "bag", "sequence", "node.log"):
        print(f"[demo]   {out / name}")
    return summary


def _json_safe(v: Any) -> Any:
    if isinstance(v, float) and not np.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _json_safe(x) for k, x in v.items()}
    return v


def _latency(s: dict[str, Any], f: Any) -> str:
    points = f"{f(s['query_points_ms'], '.1f')} ms / {s['query_points']} points"
    return f"{points}, {f(s['query_box_ms'], '.1f')} ms / {s['query_box_cells']} box cells"


def _print_table(s: dict[str, Any]) -> None:
    def f(v: Any, fmt: str) -> str:
        return "n/a" if v is None or (isinstance(v, float) and not np.isfinite(v)) else format(v, fmt)

    rows = [
        ("frames", f(s["frames"], "d")),
        ("input Hz", f(s["input_hz"], ".1f")),
        ("integrate Hz", f"{f(s['integrate_hz'], '.1f')} (integrated {s['integrated']})"),
        ("dropped", f(s["dropped"], "d")),
        ("Gaussians", f(s["gaussians"], "d")),
        ("MB", f(s["mb"], ".1f")),
        (
            "query latency",
            f"{f(s['query_points_ms'], '.1f')} ms / {s['query_points']} points, "
            f"{f(s['query_box_ms'], '.1f')} ms / {s['query_box_cells']} box cells",
        ),
        ("IoU", f"{f(s['iou'], '.3f')} on voxels the map knows, {f(s['iou_observed'], '.3f')} on all the depth saw"),
        ("mIoU", f"{f(s['miou'], '.3f')} on voxels the map knows, {f(s['miou_observed'], '.3f')} on all the depth saw"),
        ("wall time", f"{f(s['wall_s'], '.1f')} s"),
    ]
    width = max(len(k) for k, _ in rows)
    print("+" + "-" * (width + 2) + "+" + "-" * 62)
    for k, v in rows:
        print(f"| {k:<{width}} | {v}")
    print("+" + "-" * (width + 2) + "+" + "-" * 62)


def main(args: argparse.Namespace) -> int:
    """Run ``gem-occ demo``."""
    run_demo(args)
    return 0
