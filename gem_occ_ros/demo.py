"""``gem-occ demo`` (``make demo``): the main job end to end over real DDS on this machine.

simulate a multi-room HIOcc sequence -> MCAP rosbag2 -> ``gem_occ_node`` (subprocess, config/gem_occ.yaml)
<- ``gem-occ play`` (subprocess) -> query_occupancy (points and a box) -> save_map -> IoU / mIoU against
the simulator's ground truth -> table, ``summary.json`` and ``map.png`` under ``out/demo/``.

Every process it starts runs with localhost-only discovery, the repo's Fast DDS profile and a ROS_DOMAIN_ID
of the demo's own. Parts of the project that are not installed are reported as MISSING.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from gem_occ_ros.errors import DataError
from gem_occ_ros.ros.environment import local_ros_environment, stop_process, use_local_transport

if TYPE_CHECKING:
    from gem_occ_ros.mapper import Mapper

__all__ = ["add_arguments", "main", "run_demo"]

_PKG = Path(__file__).resolve().parent
_REPO = _PKG.parent
_ROS_VARS = ("ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTRTPS_DEFAULT_PROFILES_FILE", "ROS_DOMAIN_ID")
PANO_FRAMES = 60  # default viewpoints with --pano
PANO_RATE = 3.0  # default playback rate with --pano: one 6-camera group every 0.33 s (integrate ~200 ms, spikes 0.65 s)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``gem-occ demo``."""
    parser.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    parser.add_argument("--scene", choices=("room", "building"), default="building", help="simulated scene")
    parser.add_argument("--seed", type=int, default=0, help="simulator seed")
    parser.add_argument(
        "--frames",
        type=int,
        default=None,
        help=f"frames to simulate (default 150 = 15 s at 10 Hz; with --pano: {PANO_FRAMES} viewpoints, 1 s apart)",
    )
    parser.add_argument("--width", type=int, default=320, help="image width")
    parser.add_argument("--height", type=int, default=240, help="image height")
    parser.add_argument(
        "--rate", type=float, default=None, help=f"bag playback rate (default 1; with --pano {PANO_RATE:g})"
    )
    parser.add_argument("--config", default=None, help="parameters file (default config/gem_occ.yaml)")
    parser.add_argument(
        "--pano",
        action="store_true",
        help="pano-group sequence: 6 cube-face sub-cameras per viewpoint, mapped as one group by the node",
    )
    parser.add_argument("--pano-size", type=int, default=96, help="cube face side in pixels with --pano (default 96)")
    parser.add_argument("--floors", type=int, choices=(1, 2), default=1, help="storeys of the building scene")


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
    env = local_ros_environment()
    domain_id = use_local_transport(env)

    from gem_occ_ros.bag.convert import write_observations
    from gem_occ_ros.bag.metrics import map_metrics
    from gem_occ_ros.bag.sequence import open_sequence, sequence_steps
    from gem_occ_ros.config import MapperConfig
    from gem_occ_ros.data.metrics import json_safe
    from gem_occ_ros.data.sim import PANO_FACES, simulate
    from gem_occ_ros.eval.evaluate import evaluate_map as evaluate_surface
    from gem_occ_ros.eval.evaluate import sequence_target
    from gem_occ_ros.mapper import load_map
    from gem_occ_ros.viz.map_picture import render_map_picture

    pano = bool(getattr(args, "pano", False))
    frames = args.frames if args.frames is not None else (PANO_FRAMES if pano else 150)
    rate = args.rate if args.rate is not None else (PANO_RATE if pano else 1.0)
    pano_size = int(getattr(args, "pano_size", 96))
    floors = int(getattr(args, "floors", 1))
    if pano and pano_size < 16:
        raise DataError(f"demo: --pano-size {pano_size} is too small (at least 16)")
    out = Path(args.out).resolve()
    for sub in ("sequence", "bag", "maps"):
        shutil.rmtree(out / sub, ignore_errors=True)
    out.mkdir(parents=True, exist_ok=True)
    config = _config_file(args.config)
    cfg = MapperConfig.from_yaml(config)
    cameras = [f"cam_{face}" for face in PANO_FACES] if pano else list(cfg.cameras)
    step = _Steps()
    print(f"[demo] ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, localhost only, config {config}")

    storeys = f"{floors}-storey " if args.scene == "building" and (pano or floors != 1) else ""
    what = (
        f"{frames} pano groups of 6 x {pano_size}x{pano_size}"
        if pano
        else f"{frames} frames, {args.width}x{args.height}"
    )
    with step(f"simulate a {storeys}{args.scene} ({what})"):
        seq_dir = simulate(
            args.scene,
            args.seed,
            out=out / "sequence",
            frames=frames,
            width=args.width,
            height=args.height,
            pano=pano,
            pano_size=pano_size,
            floors=floors,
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
    if pano:
        # The bag's camera namespaces (gem_occ_ros.bag.frames: /<cam>/image ...), one group per stamp.
        node_cmd += ["-p", "cameras:=[" + ",".join(f"'{c}'" for c in cameras) + "]"]
    (out / "maps").mkdir(parents=True, exist_ok=True)
    node = subprocess.Popen(node_cmd, env=env, stdout=node_log, stderr=subprocess.STDOUT)
    summary: dict[str, Any] = {"frames": bag.frames, "bag": str(out / "bag"), "sequence": str(seq_dir)}
    if pano:
        summary.update({"pano": True, "cameras": cameras, "pano_size": pano_size, "floors": floors})
    import rclpy

    from gem_occ_ros.ros.client import GemOccClient

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    client = None
    try:
        client = GemOccClient(cameras, context=ctx)
        with step("start gem_occ_node"):
            # The node opens its topics and services only after its kernel warm-up (~45 s on a cold numba
            # cache, ~1 s later); the first /diagnostics then says its executor spins and reads the inputs.
            client.wait_for_node(timeout=180.0)
            client.wait_for(lambda: client.diag_count > 0, 60.0, what="the node's first /diagnostics")
        with step(f"play the bag over ROS 2 (rate {rate:g})"):
            # Every stream of every camera, so no first message (best-effort) goes to a topic not matched yet.
            played_topics = [t for t in sorted(bag.counts) if any(t.startswith(f"/{c}/") for c in cameras)]
            waits = [a for t in played_topics for a in ("--wait-for", t)]
            play_cmd = [sys.executable, "-m", "gem_occ_ros.cli", "play", str(out / "bag"), "--rate", str(rate),
                        *waits]  # fmt: skip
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
            if pano and cfg.publish_rate > 0:
                # The publish timer sends the graph of the final map within one period of the last integrate.
                time.sleep(1.0 / cfg.publish_rate + 0.5)
        diag = dict(client.diagnostics)
        graph_msg, markers_msg, graph_count = client.latest_graph()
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
        node_rc = stop_process(node, timeout=20.0)
        node_log.close()
    map_path = out / "maps" / "demo.gemocc"
    with step("metrics against the simulator's ground truth, picture"):
        mapper = load_map(map_path)
        metrics = map_metrics(mapper, gt, sequence=seq)
        target = sequence_target(seq, max_range=mapper.config.mapper.max_range)
        surface = evaluate_surface(mapper, target, latency=False)
        png = render_map_picture(mapper, out / "map.png", title=f"gem-occ demo: {seq.scene_id}")
    stamps = [float(fr.get("stamp", i)) for i, fr in enumerate(seq.meta.get("frames", []))]
    span = (max(stamps) - min(stamps)) / rate if len(stamps) > 1 and rate > 0 else 0.0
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
            "iou_surface": surface["all_observed"]["iou"],
            "miou_surface": surface["all_observed"]["miou"],
            "surface": surface,
            "submap_graph": _graph_summary(graph_msg, markers_msg, graph_count),
            "map_submap_graph": _map_graph_summary(mapper),
            "node_exit": node_rc,
            "steps_s": step.times,
            "wall_s": step.total,
            "map": str(map_path),
            "picture": str(png),
        }
    )
    if pano:
        summary.update(_pano_diagnostics(diag, cameras))
    (out / "summary.json").write_text(json.dumps(json_safe(summary), indent=2) + "\n")
    _print_table(summary)
    print(f"[demo] files under {out}:")
    for name in ("summary.json", "map.png", "maps/demo.gemocc", "bag", "sequence", "node.log"):
        print(f"[demo]   {out / name}")
    return summary


def _graph_summary(graph: Any, markers: Any, count: int) -> dict[str, Any] | None:
    """What the node last published on gem_occ/submap_graph (and its markers), with consistency checks."""
    if graph is None:
        return None
    ids = [int(s.id) for s in graph.submaps]
    out: dict[str, Any] = {
        "messages": count,
        "frame_id": graph.header.frame_id,
        "stamp": graph.header.stamp.sec + graph.header.stamp.nanosec * 1e-9,
        "submaps": len(ids),
        "edges": len(graph.edges),
        "active": int(graph.active_submap),
        "active_is_a_submap": int(graph.active_submap) in ids,
        "edges_between_submaps": all(int(e.from_id) in ids and int(e.to_id) in ids for e in graph.edges),
        "floor_levels": sorted({int(s.floor_level) for s in graph.submaps}),
        "gaussians": sum(int(s.num_gaussians) for s in graph.submaps),
        "markers": None,
    }
    if markers is not None:
        from visualization_msgs.msg import Marker

        ms = list(markers.markers)
        cubes = [m for m in ms if m.type == Marker.CUBE and m.action == Marker.ADD]
        lines = [m for m in ms if m.type == Marker.LINE_LIST]
        out["markers"] = {
            "total": len(ms),
            "delete_all_first": bool(ms) and ms[0].action == Marker.DELETEALL,
            "cubes": len(cubes),
            "cube_ids": sorted(int(m.id) for m in cubes),
            "cubes_positive_size": all(min(m.scale.x, m.scale.y, m.scale.z) > 0 for m in cubes),
            "texts": sum(m.type == Marker.TEXT_VIEW_FACING for m in ms),
            "line_points": sum(len(m.points) for m in lines),
            "frame_ids": sorted({m.header.frame_id for m in ms}),
        }
    return out


def _map_graph_summary(mapper: Mapper) -> dict[str, Any] | None:
    """The building graph stored in the saved map (None for a flat map)."""
    g = mapper.submap_graph()
    if g is None:
        return None
    return {
        "submaps": len(g.nodes),
        "edges": len(g.edges),
        "active": int(g.active_submap),
        "floor_levels": sorted({int(n.floor_level) for n in g.nodes}),
    }


def _pano_diagnostics(diag: dict[str, str], cameras: list[str]) -> dict[str, Any]:
    """Group-level counters of the node's last /diagnostics: synced, partial, drops by reason, images per face."""

    def num(key: str) -> float | None:
        try:
            return float(diag[key])
        except (KeyError, ValueError):
            return None

    def count(key: str) -> int | None:
        v = num(key)
        return None if v is None else int(v)

    return {
        "frames_synced": count("frames_synced"),
        "partial_groups": count("partial_groups"),
        "drops": {k.split(".", 1)[1]: int(float(v)) for k, v in diag.items() if k.startswith("dropped.")},
        "images_received": {c: count(f"received.{c}/image") or 0 for c in cameras},
        "integrate_ms_mean": num("integrate_ms_mean"),
        "integrate_ms_max": num("integrate_ms_max"),
    }


def _latency(s: dict[str, Any], f: Any) -> str:
    points = f"{f(s['query_points_ms'], '.1f')} ms / {s['query_points']} points"
    return f"{points}, {f(s['query_box_ms'], '.1f')} ms / {s['query_box_cells']} box cells"


def _print_table(s: dict[str, Any]) -> None:
    def f(v: Any, fmt: str) -> str:
        return "n/a" if v is None or (isinstance(v, float) and not np.isfinite(v)) else format(v, fmt)

    pano = bool(s.get("pano"))
    frames = f(s["frames"], "d")
    integrated = f"integrated {s['integrated']}"
    dropped = f(s["dropped"], "d")
    if pano:
        size = s["pano_size"]
        frames += f" pano groups of {len(s['cameras'])} cameras ({size}x{size} cube faces)"
        integrated += (
            f" groups, {f(s.get('integrate_ms_mean'), '.0f')} ms mean / {f(s.get('integrate_ms_max'), '.0f')} max"
        )
        reasons = ", ".join(f"{k} {v}" for k, v in sorted(s.get("drops", {}).items()))
        dropped += f"{f' ({reasons})' if reasons else ''}, {f(s.get('partial_groups'), 'd')} partial groups"
    rows = [
        ("frames", frames),
        ("input Hz", f(s["input_hz"], ".1f")),
        ("integrate Hz", f"{f(s['integrate_hz'], '.1f')} ({integrated})"),
        ("dropped", dropped),
        ("Gaussians", f(s["gaussians"], "d")),
        ("MB", f(s["mb"], ".1f")),
        (
            "query latency",
            f"{f(s['query_points_ms'], '.1f')} ms / {s['query_points']} points, "
            f"{f(s['query_box_ms'], '.1f')} ms / {s['query_box_cells']} box cells",
        ),
        ("IoU", f"{f(s['iou'], '.3f')} on voxels the map knows, {f(s['iou_observed'], '.3f')} on all the depth saw"),
        ("mIoU", f"{f(s['miou'], '.3f')} on voxels the map knows, {f(s['miou_observed'], '.3f')} on all the depth saw"),
        (
            "surface GT",
            f"IoU {f(s['iou_surface'], '.3f')}, mIoU {f(s['miou_surface'], '.3f')} on all the depth saw "
            "(docs/evaluation.md)",
        ),
    ]
    if pano:
        rows.append(("submap graph", _graph_row(s.get("submap_graph"), s.get("map_submap_graph"))))
    rows.append(("wall time", f"{f(s['wall_s'], '.1f')} s"))
    width = max(len(k) for k, _ in rows)
    print("+" + "-" * (width + 2) + "+" + "-" * 62)
    for k, v in rows:
        print(f"| {k:<{width}} | {v}")
    print("+" + "-" * (width + 2) + "+" + "-" * 62)


def _graph_row(topic: dict[str, Any] | None, saved: dict[str, Any] | None) -> str:
    if topic is None:
        text = "nothing received on gem_occ/submap_graph"
    else:
        text = f"{topic['submaps']} submaps, {topic['edges']} edges, active {topic['active']} (topic)"
    if saved is not None:
        text += f"; saved map {saved['submaps']} / {saved['edges']} / {saved['active']}"
    return text


def main(args: argparse.Namespace) -> int:
    """Run ``gem-occ demo``."""
    run_demo(args)
    return 0
