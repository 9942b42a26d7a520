"""``gem-occ bench node``: end-to-end rate of ``gem_occ_node`` over real DDS on this host.

Starts the node as a subprocess, publishes RGB-D frames (image, camera_info, depth, pose) of the analytic
box room at a fixed rate, queries the map while it integrates and again once it is idle, and reports frames
integrated per second, the drop rate, where a frame's time goes (conversion, queue, integrate stages, the
worker off the CPU) and the query latency while integrating and idle, as a table and as JSON.

A query's latency is the service round trip (request serialization, DDS, rclpy's deserialization of the
points, the node's handler, the response back): the request is built once, as a caller with a fixed set of
probe points does, with the points packed in ``points_xyz``; building it is reported on its own, and the
same points sent as ``geometry_msgs/Point`` objects are timed idle beside it.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from gem_occ_ros.config import MapperConfig
from gem_occ_ros.errors import GemOccError
from gem_occ_ros.ros.environment import local_ros_environment, stop_process, use_local_transport

__all__ = ["add_arguments", "main", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``gem-occ bench node``."""
    parser.add_argument("--rate", type=float, default=15.0, help="publish rate (Hz), default 15")
    parser.add_argument("--seconds", type=float, default=10.0, help="publish for this long (s), default 10")
    parser.add_argument("--width", type=int, default=320, help="image width (px), default 320")
    parser.add_argument("--height", type=int, default=240, help="image height (px), default 240")
    parser.add_argument("--config", type=Path, default=None, help="parameters YAML (default: built-in defaults)")
    parser.add_argument("--queue-size", type=int, default=None, help="override node.queue_size")
    parser.add_argument("--policy", choices=("drop_oldest", "keep_latest"), default=None, help="node.queue_policy")
    parser.add_argument("--semantic", action="store_true", help="also publish the semantic label image")
    parser.add_argument("--query-points", type=int, default=2000, help="points per query, default 2000")
    parser.add_argument("--query-period", type=float, default=0.5, help="seconds between queries while integrating")
    parser.add_argument("--idle-queries", type=int, default=40, help="queries once the node is idle, default 40")
    parser.add_argument(
        "--read-view-hold", type=float, default=None, help="override node.read_view_hold (0 = readers wait)"
    )
    parser.add_argument("--query-threads", type=int, default=None, help="override node.query_threads")
    parser.add_argument("--gil-switch-interval", type=float, default=None, help="override node.gil_switch_interval (s)")
    parser.add_argument("--json", type=Path, default=None, help="also write the results as JSON here")
    parser.add_argument("--log", type=Path, default=None, help="keep the node's log here")


def _node_command() -> list[str]:
    script = Path(sys.executable).with_name("gem_occ_node")
    return [str(script)] if script.exists() else [sys.executable, "-m", "gem_occ_ros.ros.node"]


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Run the benchmark; returns the results (see the keys of the table)."""
    env = local_ros_environment()
    domain_id = use_local_transport(env)
    import rclpy

    from gem_occ_ros.data.box_room import BoxRoom
    from gem_occ_ros.ros.client import GemOccClient, serialization_ms

    cfg = MapperConfig.from_yaml(args.config) if args.config else MapperConfig()
    if args.queue_size is not None:
        cfg.node.queue_size = args.queue_size
    if args.policy is not None:
        cfg.node.queue_policy = args.policy
    if args.read_view_hold is not None:
        cfg.node.read_view_hold = args.read_view_hold
    if args.query_threads is not None:
        cfg.node.query_threads = args.query_threads
    if args.gil_switch_interval is not None:
        cfg.node.gil_switch_interval = args.gil_switch_interval
    cfg.node.diagnostics_period = 0.5
    room = BoxRoom(width=args.width, height=args.height)
    n_distinct = 60
    frames = [room.observation(i, n_distinct) for i in range(n_distinct)]
    rng = np.random.default_rng(0)
    query_pts = rng.uniform((0.2, 0.2, 0.2), (4.8, 3.8, 2.4), (args.query_points, 3))

    with tempfile.TemporaryDirectory(prefix="gem_occ_bench_") as tmp:
        cfg.map_dir = str(Path(tmp) / "maps")
        params = Path(tmp) / "params.yaml"
        cfg.to_yaml(params)
        log = Path(tmp) / "node.log"
        with log.open("w") as fh:
            proc = subprocess.Popen(
                [*_node_command(), "--ros-args", "--params-file", str(params)],
                env=env,
                stdout=fh,
                stderr=subprocess.STDOUT,
                cwd=tmp,
            )
        ctx = rclpy.context.Context()
        rclpy.init(context=ctx, domain_id=domain_id)
        client = None
        try:
            client = GemOccClient(context=ctx)
            try:
                client.wait_for_node()
            except AssertionError as exc:
                raise GemOccError(f"gem_occ_node did not come up: {exc}\n{log.read_text()[-2000:]}") from exc
            latencies: list[float] = []
            failures = 0
            stop = threading.Event()
            t0 = time.perf_counter()
            request = client.points_request(query_pts)
            build_ms = 1e3 * (time.perf_counter() - t0)

            one_point = client.points_request(query_pts[:1])
            # The same points as geometry_msgs/Point objects, which rclpy converts one by one: what a caller
            # gains from points_xyz.
            as_objects = client.points_request(query_pts, packed=False)

            def timed_query(req: Any = request) -> tuple[float, bool]:
                t0 = time.perf_counter()
                try:
                    ok = bool(client.query(req).success)
                except AssertionError:
                    ok = False
                return time.perf_counter() - t0, ok

            def query_loop() -> None:
                nonlocal failures
                while not stop.wait(args.query_period):
                    dt, ok = timed_query()
                    latencies.append(dt)
                    failures += not ok

            base_integrated = client.diag("integrated")
            qt = threading.Thread(target=query_loop, daemon=True)
            period, published = 1.0 / args.rate, max(1, round(args.seconds * args.rate))
            t_start = time.monotonic()
            qt.start()
            for k in range(published):  # on a fixed schedule: a late frame does not shift the later ones
                time.sleep(max(0.0, t_start + k * period - time.monotonic()))
                obs = frames[k % n_distinct]
                obs.stamp = k * period
                client.publish_frame(obs, semantic=args.semantic)
            t_pub = time.monotonic() - t_start + period
            # The integrate rate under load: frames integrated while the inputs were coming in.
            time.sleep(0.6)  # one diagnostics period, so the counters cover the publishing window
            integrated_window = client.diag("integrated") - base_integrated
            stop.set()
            qt.join(timeout=30.0)
            d_load = dict(client.diagnostics)  # the handler's parts of the last queries while integrating
            client.wait_for(lambda: client.diag("queue_length") == 0, 60.0, what="the queue to drain")
            time.sleep(0.6)
            idle: list[float] = []
            idle_one: list[float] = []  # the per-call cost whatever the size: the floor under the 2,000 points
            idle_objects: list[float] = []
            # The 2,000-point calls last: the handler's parts in the diagnostics are those of its last 20 calls.
            for req, out in ((one_point, idle_one), (as_objects, idle_objects), (request, idle)):
                for _ in range(args.idle_queries):
                    dt, ok = timed_query(req)
                    out.append(dt)
                    failures += not ok
                    time.sleep(0.02)
            time.sleep(0.6)
            d = dict(client.diagnostics)
            answer = client.query(request)
            request_ser, request_de = serialization_ms(request)
            objects_ser, objects_de = serialization_ms(as_objects)
            answer_ser, answer_de = serialization_ms(answer)
        finally:
            if client is not None:
                client.close()
            rclpy.try_shutdown(context=ctx)
            stop_process(proc)
            if args.log is not None:
                args.log.parent.mkdir(parents=True, exist_ok=True)
                args.log.write_text(log.read_text(errors="replace"))

    def num(key: str) -> float:
        return float(d.get(key, 0.0))

    received, synced = num("received.camera/image"), num("frames_synced")
    integrated, dropped = num("integrated"), num("dropped")
    lat = np.array(latencies) * 1e3 if latencies else np.zeros(1)
    idle_lat = np.array(idle) * 1e3 if idle else np.zeros(1)

    def family(src: dict[str, str], prefix: str) -> dict[str, float]:
        return {k.split(".", 1)[1]: float(v) for k, v in src.items() if k.startswith(prefix + ".")}

    drops = {k.split(".", 1)[1]: int(float(v)) for k, v in d.items() if k.startswith("dropped.")}
    return {
        "resolution": f"{args.width}x{args.height}",
        "publish_hz": published / t_pub if t_pub > 0 else 0.0,
        "published": published,
        "received": int(received),
        "synced": int(synced),
        "integrated": int(integrated),
        "integrated_hz": integrated_window / t_pub if t_pub > 0 else 0.0,
        "dropped": int(dropped),
        "drops": drops,
        "drop_rate": dropped / synced if synced else 0.0,
        "lost_in_transport": int(published - received),
        "integrate_ms_mean": num("integrate_ms_mean"),
        "integrate_ms_max": num("integrate_ms_max"),
        "integrate_ms_by_stage": family(d, "integrate_ms_mean"),
        "frame_ms": family(d, "frame_ms_mean"),
        "publish_ms": {k.split(".", 1)[1]: float(v) for k, v in d.items() if k.startswith("publish_ms.")},
        "queries": len(latencies),
        "query_failures": failures,
        "query_points": args.query_points,
        "query_ms_p50": float(np.percentile(lat, 50)),
        "query_ms_p95": float(np.percentile(lat, 95)),
        "query_ms_max": float(lat.max()),
        "query_parts_ms_integrating": family(d_load, "query_ms_mean"),
        "handler_ms_p95_integrating": float(d_load.get("query_ms_p95", 0.0)),
        "query_parts_ms_slowest_integrating": family(d_load, "query_ms_slowest"),
        "idle_queries": len(idle),
        "idle_query_ms_p50": float(np.percentile(idle_lat, 50)),
        "idle_query_ms_p95": float(np.percentile(idle_lat, 95)),
        "idle_one_point_ms_p50": float(np.median(np.array(idle_one) * 1e3)) if idle_one else 0.0,
        "idle_point_objects_ms_p50": float(np.median(np.array(idle_objects) * 1e3)) if idle_objects else 0.0,
        "query_parts_ms_idle": family(d, "query_ms_mean"),
        "query_request_build_ms": build_ms,
        "rclpy_ms": {
            "request_serialize": request_ser,
            "request_deserialize": request_de,
            "response_serialize": answer_ser,
            "response_deserialize": answer_de,
            "point_objects_serialize": objects_ser,
            "point_objects_deserialize": objects_de,
        },
        "gil_wait_ms_integrating": family(d_load, "gil_wait_ms"),
        "gil_wait_ms_idle": family(d, "gil_wait_ms"),
        "reads_from_view": int(num("reads.from_view")),
        "reads_from_map": int(num("reads.from_map")),
        "read_wait_ms_max": num("reads.wait_ms_max"),
        "read_view_hold": cfg.node.read_view_hold,
        "query_threads": cfg.node.query_threads,
        "gil_switch_interval": cfg.node.gil_switch_interval,
        "gil_switch_ms_node": num("gil_switch_ms"),
        "gaussians": int(num("gaussians")),
        "memory_mb": num("memory_mb"),
        "queue_size": cfg.node.queue_size,
        "queue_policy": cfg.node.queue_policy,
    }


def _parts(parts: dict[str, float]) -> str:
    return ", ".join(f"{k} {v:.1f}" for k, v in parts.items()) or "n/a"


def _table(r: dict[str, Any]) -> str:
    rows = [
        ("resolution", r["resolution"]),
        ("published", f"{r['published']} at {r['publish_hz']:.1f} Hz"),
        ("received by the node", f"{r['received']} ({r['lost_in_transport']} lost in transport)"),
        ("integrated", f"{r['integrated']} ({r['integrated_hz']:.1f} Hz while publishing)"),
        ("dropped", f"{r['dropped']} ({100 * r['drop_rate']:.0f}% of synced; {r['drops'] or 'none'})"),
        ("integrate ms mean / max", f"{r['integrate_ms_mean']:.1f} / {r['integrate_ms_max']:.1f}"),
        (
            "  by stage (ms, mean)",
            ", ".join(f"{k} {v:.1f}" for k, v in r["integrate_ms_by_stage"].items() if k != "total") or "n/a",
        ),
        ("  outside integrate (ms, mean)", ", ".join(f"{k} {v:.1f}" for k, v in r["frame_ms"].items()) or "n/a"),
        ("GIL wait integrating (ms)", _parts(r["gil_wait_ms_integrating"])),
        ("GIL wait idle (ms)", _parts(r["gil_wait_ms_idle"])),
        ("last publish (ms)", ", ".join(f"{k} {v:.0f}" for k, v in r["publish_ms"].items()) or "n/a"),
        (
            f"query {r['query_points']} pts integrating p50/p95/max",
            f"{r['query_ms_p50']:.1f} / {r['query_ms_p95']:.1f} / {r['query_ms_max']:.1f} ms ({r['queries']} queries)",
        ),
        ("  in the handler (ms, mean)", _parts(r["query_parts_ms_integrating"])),
        ("  in the handler p95 (ms)", f"{r['handler_ms_p95_integrating']:.1f}"),
        ("  slowest in the handler (ms)", _parts(r["query_parts_ms_slowest_integrating"])),
        (
            f"query {r['query_points']} pts idle p50/p95",
            f"{r['idle_query_ms_p50']:.1f} / {r['idle_query_ms_p95']:.1f} ms ({r['idle_queries']} queries)",
        ),
        ("  in the handler (ms, mean)", _parts(r["query_parts_ms_idle"])),
        ("query 1 pt idle p50 (ms)", f"{r['idle_one_point_ms_p50']:.1f}"),
        (f"query {r['query_points']} pts as Point[] idle p50 (ms)", f"{r['idle_point_objects_ms_p50']:.1f}"),
        ("  request build, once (ms)", f"{r['query_request_build_ms']:.1f}"),
        ("  rclpy (de)serialization (ms)", _parts(r["rclpy_ms"])),
        (
            "reads from view / map",
            f"{r['reads_from_view']} / {r['reads_from_map']} (longest wait for the map {r['read_wait_ms_max']:.0f} ms; "
            f"node.read_view_hold {r['read_view_hold']:g} s; node.query_threads {r['query_threads']}; "
            f"GIL switch interval in the node {r['gil_switch_ms_node']:g} ms)",
        ),
        ("Gaussians / MB", f"{r['gaussians']} / {r['memory_mb']:.1f}"),
        ("queue", f"{r['queue_size']} ({r['queue_policy']})"),
    ]
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)


def main(args: argparse.Namespace) -> int:
    """Entry point of ``gem-occ bench node``."""
    if args.rate <= 0 or args.seconds <= 0:
        raise GemOccError("--rate and --seconds must be positive")
    results = run(args)
    print(_table(results))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2))
        print(f"results: {args.json}")
    return 0
