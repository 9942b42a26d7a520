"""``gem-occ bench node`` runs end to end (short and small here; the real numbers come from the command)."""

from __future__ import annotations

import json

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_bench_node_short_run(tmp_path, capsys):
    from gem_occ_ros.cli import main

    out = tmp_path / "bench.json"
    rc = main(["bench", "node", "--seconds", "2", "--width", "160", "--height", "120", "--json", str(out)])
    assert rc == 0
    r = json.loads(out.read_text())
    assert r["published"] == 30, r
    assert r["received"] > 0 and r["integrated"] > 0, r
    assert r["integrated"] + r["dropped"] <= r["synced"] <= r["received"]
    assert r["queries"] >= 1 and r["query_failures"] == 0
    assert "integrated" in capsys.readouterr().out
