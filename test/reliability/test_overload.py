"""Overload of a real ``gem_occ_node``: input at 2.5x its processing rate, queries and a query storm meanwhile.

Bounded for CI (about a minute in all); ``tools/soak.py`` runs the same harness for ten minutes and longer.
Everything stays on this host, in the test run's own domain (test/conftest.py).

Figures behind the bounds (this 2-core shared machine, box room 320x240, default parameters): processing rate
~18 Hz (55 ms per frame at a gentle rate), ~11 Hz integrated under a 45 Hz input; a 1000-point query under
overload 50..1200 ms. Queries are answered one at a time from a line of ``node.max_waiting_queries`` places,
none waiting longer than ``node.query_wait_timeout``; the rest are answered "busy" at once. In CI the line is
shorter than the storm (4 places, 3 s; 12 clients x 2 calls), so every kind of answer occurs;
integration during it at ~70 % of its rate before; RSS within +-6 % of its level after warm-up. The bounds leave
a margin of 2..4x for a loaded CI machine.
"""

from __future__ import annotations

import importlib.util
import statistics
import sys
import time
from pathlib import Path

import pytest

from gem_occ_ros.config import MapperConfig

pytestmark = [pytest.mark.ros, pytest.mark.slow]

_spec = importlib.util.spec_from_file_location(
    "gem_occ_soak", Path(__file__).resolve().parents[2] / "tools" / "soak.py"
)
assert _spec is not None and _spec.loader is not None
soak = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = soak  # dataclasses look their module up there
_spec.loader.exec_module(soak)

FACTOR = 2.5  # input rate / processing rate
OVERLOAD_S = 26.0
WARM_UP_S = 15.0
"""RSS is judged after this much overload: by then the queue and the DDS histories are full, the 24 poses have
been integrated at least once (the map stops growing), and the allocator's pools have reached their working size
(at a 50 Hz input RSS climbs for 15..20 s: 390 -> 440 MB, then holds)."""
RSS_BAND = 0.10  # every sample after warm-up within +-10 % of their median
QUERY_BOUND_S = 5.0  # one 1000-point query under overload
STORM_CLIENTS, STORM_CALLS = 12, 2
"""More clients than the rmw's default service history of 10: each call is answered (none dropped)."""
LINE, LINE_WAIT_S = 4, 3.0
"""node.max_waiting_queries and node.query_wait_timeout of the test's node: a line shorter than the storm, so
the storm sees both refusals (line full, wait too long) beside answers from the map."""
STORM_CALL_BOUND_S = 20.0  # the storm's client timeout
ANSWER_BOUND_S = LINE_WAIT_S + QUERY_BOUND_S  # any call: its wait in line, then one query
STORM_RESEND_S = 15.0  # a resend only for a call surely lost: resends of slow calls lengthen the line
STORM_RATE_FLOOR = 0.25  # integrated frames/s during the storm over the rate before it
STORM_WINDOW_S = 3.0
"""The storm's rate is counted over at least this long from its start: /diagnostics counts the integrated frames
once a second, and a storm answered within a second would otherwise see no count change at all."""
INTEGRATE_MS_BOUND = 5000.0  # the slowest integrate /diagnostics reports during the storm


def test_overload_memory_queries_drops_and_storm(write_params, start_node, client, rclpy_context, tmp_path):
    cfg = MapperConfig()
    cfg.map_dir = str(tmp_path / "maps")
    cfg.node.max_waiting_queries, cfg.node.query_wait_timeout = LINE, LINE_WAIT_S
    node = start_node(write_params(tmp_path / "params.yaml", cfg), name="overload")
    client.wait_for_node(timeout=180.0)
    feeder = soak.Feeder(client)

    proc_hz = soak.calibrate(client, feeder)
    rate = min(FACTOR * proc_hz, 60.0)
    feeder.start(rate)
    t0 = time.monotonic()
    rss: list[tuple[float, float]] = []
    queries: list[float] = []
    while (t := time.monotonic() - t0) < OVERLOAD_S:
        rss.append((t, soak.rss_mb(node.proc.pid)))
        queries.append(soak.query_latency(client, timeout=QUERY_BOUND_S + 10.0))
        time.sleep(max(0.0, 1.0 - (time.monotonic() - t0 - t)))
    assert node.proc.poll() is None, node.output()[-3000:]

    # Overloaded indeed: most of the input is dropped by the queue, and counted.
    integrated_hz = client.diag("integrated_hz")
    assert client.diag("dropped.queue_full") > 0, client.diagnostics
    assert rate >= 2.0 * min(proc_hz, max(integrated_hz, 1e-3)), (rate, proc_hz, integrated_hz)

    warm = [mb for t, mb in rss if t >= WARM_UP_S]
    level = statistics.median(warm)
    assert all(abs(mb / level - 1.0) <= RSS_BAND for mb in warm), f"RSS (s, MB) {rss}"
    assert max(queries) <= QUERY_BOUND_S, f"query latencies (s) {queries}"

    # The storm, with the overload going on: every call answered (from the map, or "busy" when the line is
    # full or the call's turn does not come in time), none left waiting, integration not stalled.
    before_n, before_t = client.diag("integrated"), time.monotonic()
    time.sleep(4.0)
    before_hz = (client.diag("integrated") - before_n) / (time.monotonic() - before_t)
    n0, s0 = client.diag("integrated"), time.monotonic()
    result = soak.storm(
        rclpy_context,
        clients=STORM_CLIENTS,
        calls=STORM_CALLS,
        timeout=STORM_CALL_BOUND_S,
        resend_after=STORM_RESEND_S,
    )
    time.sleep(max(0.0, s0 + STORM_WINDOW_S - time.monotonic()))
    storm_hz = (client.diag("integrated") - n0) / (time.monotonic() - s0)
    integrate_ms_max = client.diag("integrate_ms_max")
    feeder.stop()

    summary = result.summary()
    assert not result.failures, f"{summary}: {result.failures[:5]}"
    assert result.calls == STORM_CLIENTS * STORM_CALLS
    assert result.latencies, summary  # the line moves: calls are answered from the map
    assert result.busy_latencies, summary  # 12 clients at once, 4 places in line
    assert max(result.latencies + result.busy_latencies) <= ANSWER_BOUND_S, summary

    def busy_counted() -> float:
        return client.diag("queries_busy.line_full") + client.diag("queries_busy.wait_timeout")

    client.wait_for(lambda: busy_counted() >= len(result.busy_latencies), 10.0, what="the busy calls counted")
    assert client.diag("query_wait_ms_max") <= 1e3 * LINE_WAIT_S + 500.0, client.diagnostics
    assert storm_hz >= STORM_RATE_FLOOR * before_hz, (storm_hz, before_hz, summary)
    assert integrate_ms_max <= INTEGRATE_MS_BOUND, client.diagnostics

    # Every frame the node received is integrated or dropped with a reason; the rest never reached it.
    soak.wait_idle(client)
    acc = soak.accounting(client, feeder.published)
    assert acc["unaccounted"] == 0, acc
    assert acc["received"] <= acc["published"], acc
    assert acc["integrated"] + acc["dropped"] == acc["received"], acc
    assert node.proc.poll() is None, node.output()[-3000:]
