"""``gem-occ bench node`` runs end to end (short and small here; the real numbers come from the command)."""

from __future__ import annotations

import json

import pytest
from demo_support import reliable_config

pytestmark = [pytest.mark.ros, pytest.mark.slow]

# Drops of frames that left the synchronizer (the worker's queue); the others never became a synced frame.
QUEUE_DROPS = ("queue_full", "superseded", "integrate_error", "shutdown")


def test_bench_node_short_run(tmp_path, capsys):
    from gem_occ_ros.cli import main

    out = tmp_path / "bench.json"
    config = reliable_config(tmp_path / "gem_occ.yaml")
    argv = ["bench", "node", "--seconds", "2", "--width", "160", "--height", "120", "--config", str(config)]
    argv += ["--idle-queries", "5", "--gil-switch-interval", "0.002"]
    assert main([*argv, "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    assert r["published"] == 30, r
    assert r["received"] > 0 and r["integrated"] > 0, r
    assert r["lost_in_transport"] == r["published"] - r["received"] >= 0
    queue_drops = sum(r["drops"].get(k, 0) for k in QUEUE_DROPS)
    assert r["integrated"] + queue_drops <= r["synced"] <= r["received"], r  # (one may still be in the worker)
    assert sum(r["drops"].values()) == r["dropped"], r
    assert r["queries"] >= 1 and r["query_failures"] == 0
    assert r["idle_queries"] == 5 and r["idle_query_ms_p50"] > 0
    # Where the time goes: the handler's parts, a frame's path outside its integrate, how readers were served.
    assert set(r["query_parts_ms_idle"]) == {"convert", "wait", "map", "fill"}, r
    # The tail is broken down too: the slowest recent query by its parts, and the handler's p95.
    slowest = r["query_parts_ms_slowest_integrating"]
    assert set(slowest) == {"convert", "wait", "map", "fill"}, r
    assert sum(slowest.values()) > 0 and r["handler_ms_p95_integrating"] > 0, r
    assert {"convert", "queued", "worker_off_cpu"} <= set(r["frame_ms"]), r
    assert r["reads_from_view"] + r["reads_from_map"] > 0, r
    # The node process runs with the configured GIL switch interval (its /diagnostics says which).
    assert r["gil_switch_ms_node"] == pytest.approx(2.0), r
    assert r["rclpy_ms"]["request_deserialize"] > 0, r
    assert "integrated" in capsys.readouterr().out
