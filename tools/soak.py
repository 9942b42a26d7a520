"""Soak of ``gem_occ_node`` under overload: input at a multiple of its processing rate, with query bursts.

Run (outside CI; localhost only, a domain of its own)::

    .venv/bin/python tools/soak.py --minutes 10 --factor 2.5 --out out/soak

It starts a real node, measures its integrate rate (1 / mean integrate time on /diagnostics at a gentle input
rate), then publishes box-room frames at ``factor`` times that rate for ``--minutes``. Every ``--sample`` seconds
it records the node's resident memory (VmRSS of /proc/<pid>/status), its integrate rate, drops and queue, and
the latency of one 1000-point query; every ``--burst-period`` seconds a query storm (``--clients`` threads,
each with its own rclpy node, ``--calls`` calls each). At the end it stops the input, waits until the node is
idle and checks that every frame is accounted for. Writes ``soak.json`` and ``soak.md`` into ``--out``.

``test/reliability/test_overload.py`` runs the same harness (:class:`Feeder`, :func:`storm`, :func:`rss_mb`)
for a bounded time in CI.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import msg_adapters as ma  # noqa: E402
from gem_occ_ros.ros.environment import stop_process  # noqa: E402
from gem_occ_ros.ros.feed import BoxRoom, frame_messages  # noqa: E402
from gem_occ_ros.sync import PUBLISH_ORDER  # noqa: E402

__all__ = [
    "QUERY_POINTS",
    "Feeder",
    "StormResult",
    "accounting",
    "query_latency",
    "rss_mb",
    "storm",
    "wait_idle",
]

ROOM = BoxRoom()
POSES = 24  # distinct camera poses, cycled: the map stops growing once the circle is closed
QUERY_POINTS = np.random.default_rng(15).uniform((0.2, 0.2, 0.2), (4.8, 3.8, 2.4), size=(1000, 3))
"""The 1000 query points (inside the box room)."""


def rss_mb(pid: int) -> float:
    """Resident memory (MB) of process ``pid`` (VmRSS of /proc/<pid>/status)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"no VmRSS for pid {pid}")


class Feeder:
    """Publishes box-room frames through a GemOccClient's publishers at a rate, in a thread of its own.

    The messages of :data:`POSES` poses are built once; each publish stamps them anew (stamps advance with
    wall time), so the feeder costs little CPU next to the node.

    Args:
        client: A ``GemOccClient`` (its publishers are used).
    """

    def __init__(self, client: Any) -> None:
        self._client = client
        self._frames = [frame_messages(ROOM.observation(i, POSES)) for i in range(POSES)]
        self.published = 0
        self.rate = 0.0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t0 = time.time()

    def publish_one(self) -> None:
        """Publish the next frame (camera_info, pose, depth, semantic, then the image) with a new stamp."""
        msgs = self._frames[self.published % POSES]
        stamp = ma.sec_to_stamp(self._t0 + (time.time() - self._t0))
        for stream in PUBLISH_ORDER:
            msg = msgs[stream]
            msg.header.stamp = stamp
            self._client.pubs[("camera", stream)].publish(msg)
        self.published += 1

    def start(self, rate: float) -> None:
        """Publish at ``rate`` Hz until :meth:`stop` (a running feeder changes its rate)."""
        self.rate = rate
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, name="feeder", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop publishing (the frame being sent completes)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
            self._thread = None

    def _loop(self) -> None:
        nxt = time.monotonic()
        while not self._stop.is_set():
            self.publish_one()
            nxt += 1.0 / self.rate
            delay = nxt - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            else:
                nxt = time.monotonic()  # behind: no burst to catch up


def _request(points: np.ndarray) -> Any:
    from geometry_msgs.msg import Point

    from gem_occ_interfaces.srv import QueryOccupancy

    req = QueryOccupancy.Request()
    req.points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in points]
    return req


def query_latency(client: Any, points: np.ndarray = QUERY_POINTS, timeout: float = 30.0) -> float:
    """Seconds one query_occupancy of ``points`` took, through ``client`` (AssertionError unless success)."""
    req = _request(points)
    t0 = time.perf_counter()
    resp = client.call(client.query_client, req, timeout=timeout)
    dt = time.perf_counter() - t0
    if not resp.success or len(resp.state) != len(points):
        raise AssertionError(f"query failed: {resp.message!r}")
    return dt


@dataclass
class StormResult:
    """Outcome of :func:`storm`: per-call latencies (s) of the calls answered with the map and of those answered
    "busy" (the node's query line full, or a call's wait past ``node.query_wait_timeout``), the failures (no
    answer, or another refusal), the resends."""

    latencies: list[float] = field(default_factory=list)
    busy_latencies: list[float] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)
    resent: int = 0
    seconds: float = 0.0

    @property
    def calls(self) -> int:
        return len(self.latencies) + len(self.busy_latencies) + len(self.failures)

    def summary(self) -> dict[str, float]:
        lat = np.array(self.latencies) if self.latencies else np.zeros(1)
        busy = np.array(self.busy_latencies) if self.busy_latencies else np.zeros(1)
        return {
            "calls": self.calls,
            "failures": len(self.failures),
            "busy": len(self.busy_latencies),
            "busy_max_ms": round(1e3 * float(busy.max()), 1),
            "resent": self.resent,
            "seconds": round(self.seconds, 3),
            "p50_ms": round(1e3 * float(np.percentile(lat, 50)), 1),
            "p99_ms": round(1e3 * float(np.percentile(lat, 99)), 1),
            "max_ms": round(1e3 * float(lat.max()), 1),
        }


def storm(
    context: Any,
    *,
    clients: int,
    calls: int,
    points: np.ndarray = QUERY_POINTS,
    timeout: float = 30.0,
    resend_after: float | None = None,
) -> StormResult:
    """``clients`` threads, each with its own rclpy node, client and executor, make ``calls`` calls at once.

    Each thread waits for the service, then fires its calls back to back (the next after the answer); all
    start together at a barrier. A just-created client can lose a request or its answer while DDS matches
    its endpoints (``wait_for_service`` sees the service, not this client's match), so a call unanswered
    after ``resend_after`` s (default ``timeout / 2``: one resend) is sent again, the earlier request still
    awaited. A call answered ``success=false`` "busy: ..." is counted apart (the node answered at once that its
    query line is full); a call fails when the node answers another ``success=false`` or nothing answers
    within ``timeout`` s of its first send;
    its latency runs from the first send to the first answer.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.task import Future

    from gem_occ_interfaces.srv import QueryOccupancy
    from gem_occ_ros.ros.qos import service_qos

    result = StormResult()
    lock = threading.Lock()
    barrier = threading.Barrier(clients + 1)
    req = _request(points)
    resend = timeout / 2.0 if resend_after is None else resend_after

    def call(cli: Any, executor: Any) -> tuple[Any, float, int]:
        first = Future()  # done with the first answer to any of the sends

        def send() -> Any:
            fut = cli.call_async(req)
            fut.add_done_callback(lambda f: None if first.done() else first.set_result(f.result()))
            return fut

        t0 = time.perf_counter()
        futures = [send()]
        while not first.done() and (left := timeout - (time.perf_counter() - t0)) > 0:
            executor.spin_until_future_complete(first, timeout_sec=min(resend, left))
            if not first.done() and timeout - (time.perf_counter() - t0) > 0:
                futures.append(send())
        dt = time.perf_counter() - t0
        for f in futures:
            if not f.done():
                cli.remove_pending_request(f)
        return (first.result() if first.done() else None), dt, len(futures) - 1

    def run(k: int) -> None:
        node = rclpy.create_node(f"gem_occ_storm_{k}", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        try:
            # The node's service profile: the clients of one context share a participant, and the default
            # response history (10) of each overflows with the answers to the others.
            cli = node.create_client(QueryOccupancy, "gem_occ/query_occupancy", qos_profile=service_qos())
            ready = cli.wait_for_service(timeout_sec=timeout)
            barrier.wait(timeout=timeout + 10.0)
            for _ in range(calls):
                if not ready:
                    with lock:
                        result.failures.append(f"service not discovered within {timeout} s")
                    continue
                resp, dt, resent = call(cli, executor)
                with lock:
                    result.resent += resent
                    if resp is None:
                        result.failures.append(f"no answer within {timeout} s ({resent} resends)")
                    elif not resp.success and resp.message.startswith("busy:"):
                        result.busy_latencies.append(dt)  # answered: the node's line was full or too slow
                    elif not resp.success or len(resp.state) != len(points):
                        result.failures.append(f"success=false: {resp.message}")
                    else:
                        result.latencies.append(dt)
        finally:
            executor.shutdown()
            node.destroy_node()

    threads = [threading.Thread(target=run, args=(k,), daemon=True) for k in range(clients)]
    for t in threads:
        t.start()
    barrier.wait(timeout=timeout + 10.0)
    t0 = time.perf_counter()
    for t in threads:
        t.join(timeout=timeout * calls + 30.0)
    result.seconds = time.perf_counter() - t0
    return result


def wait_idle(client: Any, *, timeout: float = 60.0) -> None:
    """Wait until the node's queue is empty and its counters stop moving for three diagnostics periods."""
    deadline = time.monotonic() + timeout
    last: tuple[float, ...] | None = None
    steady = 0
    seen = client.diag_count
    while time.monotonic() < deadline:
        client.wait_for(lambda n=seen: client.diag_count > n, 10.0, what="a /diagnostics message")
        seen = client.diag_count
        now = tuple(client.diag(k) for k in ("integrated", "dropped", "received.camera/image", "queue_length"))
        steady = steady + 1 if now == last and now[3] == 0 else 0
        if steady >= 3:
            return
        last = now
    raise AssertionError(f"the node did not go idle within {timeout} s: {client.diagnostics}")


def accounting(client: Any, published: int) -> dict[str, Any]:
    """Where every published frame went, from the node's /diagnostics (call after :func:`wait_idle`).

    ``received`` images are the frames the node saw; each is integrated, dropped (by reason) or still queued.
    Published but not received: lost in transport (best-effort inputs, a full DDS history) before the node saw it.
    """
    d = dict(client.diagnostics)
    drops = {k.removeprefix("dropped."): int(v) for k, v in d.items() if k.startswith("dropped.")}
    received = int(float(d.get("received.camera/image", 0)))
    integrated = int(float(d.get("integrated", 0)))
    queued = int(float(d.get("queue_length", 0)))
    return {
        "published": published,
        "received": received,
        "transport_lost": published - received,
        "integrated": integrated,
        "dropped": sum(drops.values()),
        "drops": drops,
        "queued": queued,
        "unaccounted": received - integrated - sum(drops.values()) - queued,
    }


# ----------------------------------------------------------------------------- the soak itself
def _start_node(env: dict[str, str], workdir: Path) -> subprocess.Popen[bytes]:
    from gem_occ_ros.config import MapperConfig

    cfg = MapperConfig()
    cfg.map_dir = str(workdir / "maps")
    params = workdir / "params.yaml"
    cfg.to_yaml(params)
    script = Path(sys.executable).with_name("gem_occ_node")
    cmd = [str(script)] if script.exists() else [sys.executable, "-m", "gem_occ_ros.ros.node"]
    log = (workdir / "node.log").open("w")
    return subprocess.Popen(
        [*cmd, "--ros-args", "--params-file", str(params)], cwd=workdir, env=env, stdout=log, stderr=subprocess.STDOUT
    )


def calibrate(client: Any, feeder: Feeder, *, rate: float = 2.0, frames: int = 12) -> float:
    """The node's processing rate (Hz): 1 / mean integrate time, measured at a gentle ``rate``."""
    start = client.diag("integrated")
    feeder.start(rate)
    client.wait_for(lambda: client.diag("integrated") >= start + frames, 120.0, what=f"{frames} integrated frames")
    feeder.stop()
    return 1e3 / max(client.diag("integrate_ms_mean"), 1e-3)


def soak(
    *,
    seconds: float,
    factor: float,
    sample: float,
    burst_period: float,
    clients: int,
    calls: int,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Run the soak (see the module docstring); returns the result (samples, storms, accounting, summary)."""
    import rclpy

    from gem_occ_ros.ros.client import GemOccClient
    from gem_occ_ros.ros.environment import local_ros_environment, use_local_transport

    env = local_ros_environment()
    domain = use_local_transport(env)
    workdir = Path(tempfile.mkdtemp(prefix="gem_occ_soak_"))
    proc = _start_node(env, workdir)
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain)
    client = GemOccClient(context=ctx)
    try:
        client.wait_for_node(timeout=180.0)
        feeder = Feeder(client)
        proc_rate = calibrate(client, feeder)
        rate = min(factor * proc_rate, 60.0)
        log(f"processing rate {proc_rate:.1f} Hz; publishing at {rate:.1f} Hz for {seconds:.0f} s (pid {proc.pid})")
        feeder.start(rate)
        t0 = time.monotonic()
        samples: list[dict[str, Any]] = []
        storms: list[dict[str, Any]] = []
        prev_int, prev_t = client.diag("integrated"), t0
        next_burst = t0 + burst_period
        while (now := time.monotonic()) - t0 < seconds:
            time.sleep(max(0.0, sample - (now - prev_t)))
            now = time.monotonic()
            integ = client.diag("integrated")
            row = {
                "t_s": round(now - t0, 1),
                "rss_mb": round(rss_mb(proc.pid), 1),
                "integrated_hz": round((integ - prev_int) / (now - prev_t), 2),
                "published": feeder.published,
                "integrated": int(integ),
                "dropped": int(client.diag("dropped")),
                "queue": int(client.diag("queue_length")),
                "gaussians": int(client.diag("gaussians")),
                "integrate_ms_max": round(client.diag("integrate_ms_max"), 1),
                "query_ms": round(1e3 * query_latency(client), 1),
            }
            prev_int, prev_t = integ, now
            samples.append(row)
            log(json.dumps(row))
            if now >= next_burst:
                before = rss_mb(proc.pid)
                res = storm(ctx, clients=clients, calls=calls)
                storms.append(
                    {
                        "t_s": round(time.monotonic() - t0, 1),
                        **res.summary(),
                        "rss_before_mb": round(before, 1),
                        "rss_after_mb": round(rss_mb(proc.pid), 1),
                        "why": sorted(set(res.failures)),
                    }
                )
                log(f"storm: {storms[-1]}")
                next_burst = time.monotonic() + burst_period
        feeder.stop()
        wait_idle(client)
        acc = accounting(client, feeder.published)
        rss = [s["rss_mb"] for s in samples]
        warm = [s["rss_mb"] for s in samples if s["t_s"] >= min(60.0, seconds / 3)]
        summary = {
            "processing_hz": round(proc_rate, 2),
            "input_hz": round(rate, 2),
            "seconds": seconds,
            "rss_start_mb": rss[0],
            "rss_after_warmup_min_mb": min(warm),
            "rss_after_warmup_max_mb": max(warm),
            "rss_growth_after_warmup": round(max(warm) / min(warm) - 1.0, 4),
            **_after_first_storm(samples, storms),
            "rss_max_mb": max(rss),
            "query_ms_max": max(s["query_ms"] for s in samples),
            "query_ms_p50": float(np.median([s["query_ms"] for s in samples])),
            "storm_max_ms": max((s["max_ms"] for s in storms), default=0.0),
            "storm_failures": sum(s["failures"] for s in storms),
            "storm_busy": sum(s["busy"] for s in storms),
            "integrate_ms_max": max(s["integrate_ms_max"] for s in samples),
        }
        return {"summary": summary, "accounting": acc, "samples": samples, "storms": storms}
    finally:
        client.close()
        rclpy.try_shutdown(context=ctx)
        stop_process(proc)


def _after_first_storm(samples: list[dict[str, Any]], storms: list[dict[str, Any]]) -> dict[str, float]:
    """RSS from the end of the first storm on: the node's working size once it has answered a storm.

    A storm (new DDS endpoints, 20 answers in flight at once, the service's request and response histories
    filled) raises the node's RSS once; the allocator keeps those pages for the next storm.
    """
    after = [s["rss_mb"] for s in samples if storms and s["t_s"] >= storms[0]["t_s"]]
    if not after:
        return {}
    return {
        "rss_after_first_storm_min_mb": min(after),
        "rss_after_first_storm_max_mb": max(after),
        "rss_growth_after_first_storm": round(max(after) / min(after) - 1.0, 4),
    }


def markdown(result: dict[str, Any]) -> str:
    """The result as markdown: the summary, the accounting, and the samples as a table."""
    lines = ["| figure | value |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in result["summary"].items()]
    lines += ["", "| frames | count |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in result["accounting"].items()]
    samples = result["samples"]
    if samples:
        keys = list(samples[0])
        lines += ["", "| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
        lines += ["| " + " | ".join(str(s[k]) for k in keys) + " |" for s in samples]
    if result["storms"]:
        keys = list(result["storms"][0])
        lines += ["", "| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
        lines += ["| " + " | ".join(str(s[k]) for k in keys) + " |" for s in result["storms"]]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=10.0, help="overload duration (default 10)")
    p.add_argument("--factor", type=float, default=2.5, help="input rate / processing rate (default 2.5)")
    p.add_argument("--sample", type=float, default=5.0, help="seconds between samples (default 5)")
    p.add_argument("--burst-period", type=float, default=30.0, help="seconds between query storms (default 30)")
    p.add_argument("--clients", type=int, default=20, help="threads of a query storm (default 20)")
    p.add_argument("--calls", type=int, default=50, help="calls per storm thread (default 50)")
    p.add_argument("--out", type=Path, default=REPO / "out" / "soak", help="folder of soak.json and soak.md")
    a = p.parse_args(argv)
    result = soak(
        seconds=60.0 * a.minutes,
        factor=a.factor,
        sample=a.sample,
        burst_period=a.burst_period,
        clients=a.clients,
        calls=a.calls,
    )
    result["command"] = "tools/soak.py " + " ".join(argv if argv is not None else sys.argv[1:])
    result["host"] = {"cpus": os.cpu_count(), "note": "shared machine"}
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "soak.json").write_text(json.dumps(result, indent=1))
    (a.out / "soak.md").write_text(markdown(result))
    print(json.dumps({"summary": result["summary"], "accounting": result["accounting"]}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
