"""``gem-occ bench core`` end to end on a tiny configuration: the table, the JSON and the OctoMap comparison."""

from __future__ import annotations

import json
import math

import pytest

from gem_occ_ros.cli import main

pytestmark = pytest.mark.slow

SIZES, STRIDES, FRAMES, SKIP = ("64x48", "80x60"), (1, 2), 8, 2
STAGES = ("evidence", "free_space", "match_fuse", "maintenance")


def _positive(x: object) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x) and x > 0


def test_bench_core_table_and_json(tmp_path, capsys):
    out = tmp_path / "core.json"
    argv = ["bench", "core", "--frames", str(FRAMES), "--skip", str(SKIP), "--sizes", ",".join(SIZES)]
    assert main([*argv, "--strides", ",".join(map(str, STRIDES)), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    r = json.loads(out.read_text())
    assert (r["scene"], r["memory"], r["frames"], r["skip"]) == ("room", "flat", FRAMES, SKIP)
    assert r["threads"] >= 1 and r["classes"] == 11

    # One row per size and stride, in that order, each printed as a line of the table.
    assert [(row["size"], row["stride"]) for row in r["rows"]] == [(w, s) for w in SIZES for s in STRIDES]
    assert "OctoMap ms | ratio" in text.splitlines()[0]
    for row in r["rows"]:
        name = f"{row['size']:>8} s{row['stride']}"
        assert any(line.startswith(name) for line in text.splitlines()), name
        gem = row["gem"]
        assert _positive(gem["total"]["median"]) and gem["total"]["p95"] >= gem["total"]["median"], gem
        for stage in STAGES:  # a stage may take no time in a frame (maintenance runs every few frames)
            assert math.isfinite(gem[stage]["median"]) and gem[stage]["median"] >= 0, (stage, gem)
        assert gem["evidence"]["median"] > 0 and gem["match_fuse"]["median"] > 0, gem
        for key in ("gaussians", "bytes_per_gaussian", "memory_mb", "mb_per_m2_floor"):
            assert _positive(row[key]), (key, row)
        # The comparison the command claims: OctoMap on the same points, and the ratio of the medians.
        octo = row["octomap"]
        assert _positive(octo["ms"]["median"]) and _positive(octo["memory_mb"]) and octo["nodes"] > 0, octo
        assert row["ratio"] == pytest.approx(gem["total"]["median"] / octo["ms"]["median"])
    # More pixels, more Gaussians: the larger image at stride 1 holds the most.
    by = {(row["size"], row["stride"]): row["gaussians"] for row in r["rows"]}
    assert by[("80x60", 1)] == max(by.values())
    assert _positive(r["query_10k_ms"]) and _positive(r["box_ms"]) and r["box_cells"] == 120 * 120 * 60
    assert f"dense box 120x120x60 at 0.05 m: {r['box_ms']:.1f} ms" in text
