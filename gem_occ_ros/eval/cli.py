"""``gem-occ eval map MAP SEQ``: score a saved map against a HIOcc sequence's surface ground truth.

Prints a table (all voxels the depth saw, and the "map knows" column beside it) and writes JSON.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from gem_occ_ros.data.grid import GridSpec
from gem_occ_ros.data.metrics import json_safe
from gem_occ_ros.data.sequence import HIOccSequence
from gem_occ_ros.errors import InputError
from gem_occ_ros.eval.evaluate import evaluate_map, sequence_target
from gem_occ_ros.labels import CLASS_NAMES
from gem_occ_ros.mapper import load_map

__all__ = ["add_arguments", "format_table", "main"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``gem-occ eval map``."""
    parser.add_argument("map", help="saved map (.gemocc)")
    parser.add_argument("sequence", help="HIOcc sequence folder the map was built from (simulated or converted)")
    parser.add_argument("--out", help="JSON file to write (default: eval.json beside the map)")
    parser.add_argument(
        "--voxel", type=float, help="voxel size (m) of the evaluation grid (default: the sequence's eval grid)"
    )
    parser.add_argument(
        "--max-range",
        type=float,
        default=None,
        help="depth beyond this (m) counts as not seen (default: the map's mapper.max_range, the range it reads; "
        "0 = every depth)",
    )
    parser.add_argument("--no-latency", action="store_true", help="do not time point and box queries")


def _f(v: Any, spec: str = ".3f") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return format(v, spec)


def format_table(result: dict[str, Any]) -> str:
    """The evaluation as a plain-text table: overall scores, then per class (all observed | map knows)."""
    a, k = result["all_observed"], result["map_known"]
    rows = [
        ("", "all the depth saw", "voxels the map knows"),
        ("IoU", _f(a["iou"]), _f(k["iou"])),
        ("mIoU (11 classes)", _f(a["miou"]), _f(k["miou"])),
        ("precision", _f(a["precision"]), _f(k["precision"])),
        ("recall", _f(a["recall"]), _f(k["recall"])),
        ("free accuracy", _f(a["free_accuracy"]), _f(k["free_accuracy"])),
        ("unknown rate", _f(a["unknown_rate"]), _f(k["unknown_rate"])),
        ("scored voxels", str(a["voxels"]), str(k["voxels"])),
    ]
    for name in CLASS_NAMES:
        n = a["class_voxels"][name]
        rows.append((f"  {name} ({n} voxels)", _f(a["per_class"][name]), _f(k["per_class"][name])))
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    lines = [f"{r[0]:<{w0}}  {r[1]:>{w1}}  {r[2]:>20}" for r in rows]
    extra = [f"MB {_f(result.get('mb'), '.1f')}, explored {_f(result.get('explored_m2'), '.1f')} m²"]
    extra.append(f"{_f(result.get('mb_per_m2'), '.4f')} MB/m²")
    lat = result.get("latency")
    if lat:
        extra.append(
            f"query {int(lat['points'])} points {_f(lat['points_ms'], '.1f')} ms, "
            f"box {int(lat['box_cells'])} cells {_f(lat['box_ms'], '.1f')} ms"
        )
    return "\n".join([*lines, ", ".join(extra)])


def main(args: argparse.Namespace) -> int:
    """Run ``gem-occ eval map``."""
    seq = HIOccSequence.open(args.sequence)
    grid = seq.eval_grid()
    if args.voxel is not None:
        if args.voxel <= 0:
            raise InputError(f"--voxel must be positive, got {args.voxel}")
        grid = GridSpec.covering(grid.origin_array, grid.origin_array + grid.extent, args.voxel)
    mapper = load_map(args.map)
    max_range = mapper.config.mapper.max_range if args.max_range is None else args.max_range
    if max_range < 0:
        raise InputError(f"--max-range must be >= 0, got {max_range}")
    target = sequence_target(seq, grid=grid, max_range=max_range or None)
    result = evaluate_map(mapper, target, latency=not args.no_latency)
    result.update(
        {"map": str(args.map), "sequence": str(args.sequence), "scene_id": seq.scene_id, "max_range": max_range}
    )
    print(format_table(result))
    out = Path(args.out) if args.out else Path(args.map).with_name("eval.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(json_safe(result), indent=2) + "\n")
    print(f"wrote {out}")
    return 0
