"""``gem-occ bench building``: hierarchical vs flat memory on simulated multi-room buildings.

For each building (seed, storeys, perspective or panoramic) the simulator renders one sequence; the oracle
predictor turns it into evidence once, and the same evidence is integrated by the flat Mapper memory and by
the HierarchicalMemory. Reported per run:

- submap-to-room agreement on the simulator's room ids: every GT free voxel (0.1 m) the map has observed as
  free is given to the submap owning it; purity = share of voxels in their submap's majority room, coverage
  = share of voxels in their room's majority submap;
- recovered adjacency: a true doorway counts when its room pair is a graph edge (submaps mapped to their
  majority room); an edge is "through a wall" when its rooms share no doorway, or its opening lies more than
  1 m from every doorway of that pair;
- memory MB and MB per m² explored (floor footprint of the observed free space, per storey, same for both);
- dense-query ms: local boxes (6 x 6 x 3 m at 0.05 m around camera positions along the sequence) and the
  whole building at the evaluation voxel, hierarchical (streamed submap by submap) vs flat;
- IoU / mIoU of both on the GT grid, over voxels either map observed, and over the voxels the sequence's
  depth observed (``*_seen``: one mask for both, independent of the maps);
- integrate ms per observation, mean, median and p95, of both (flat timed once the hierarchy's worker
  threads are idle; their CPU ms per observation in ``worker_cpu_ms_per_obs_hier``); with ``--plot``, a
  figure of ms per observation against observations (running median) for every building, both memories;
- level of detail (``lod_*``, hierarchical only): the whole building at ``hierarchy.lod_voxel`` read from
  the summaries of inactive submaps (the first query, which recomputes the summaries gone stale, and the
  best of 2 after it), exact at that resolution, and exact at 0.05 m (best of 2 each), and
  the IoU of the occupied cells of the summary answer against the exact 0.05 m answer max-pooled to
  ``lod_voxel`` (a cell is occupied when any of its fine cells is).
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import replace
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from gem_occ_ros.config import MapperConfig
from gem_occ_ros.errors import InputError
from gem_occ_ros.labels import STATE_FREE, STATE_UNKNOWN
from gem_occ_ros.types import LocalEvidence, Observation, ObservationGroup

if TYPE_CHECKING:
    from gem_occ_ros.data.scene import Scene
    from gem_occ_ros.hierarchy.graph import BuildingGraph
    from gem_occ_ros.hierarchy.memory import HierarchicalMemory

_T = TypeVar("_T")

__all__ = ["add_arguments", "main", "run_building"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seeds", default="0", help="comma-separated building seeds")
    parser.add_argument("--floors", default="2", help="comma-separated storey counts (1, 2)")
    parser.add_argument(
        "--rooms-per-side",
        default="",
        help="comma-separated rooms per corridor side (2..12) for larger buildings; default: the seed's own",
    )
    parser.add_argument("--frames", type=int, default=400, help="perspective frames per building")
    parser.add_argument("--size", default="160x120", help="perspective image WxH")
    parser.add_argument("--pano", action="store_true", help="also run a panoramic (6 sub-camera) sequence")
    parser.add_argument("--pano-frames", type=int, default=60, help="panoramas per building")
    parser.add_argument("--pano-size", type=int, default=96, help="cube-face side (px)")
    parser.add_argument("--voxel", type=float, default=0.1, help="evaluation voxel (m)")
    parser.add_argument("--local-queries", type=int, default=8, help="local dense queries timed per map")
    parser.add_argument("--config", default=None, help="parameters YAML (default: built-in defaults)")
    parser.add_argument("--json", default="out/bench/building.json", help="where to write the results")
    parser.add_argument(
        "--plot", default="", help="PNG of integrate ms per observation against observations (none when empty)"
    )
    parser.add_argument(
        "--plot-also", default="", help="comma-separated JSON files of earlier runs whose rows join the plot"
    )


def _sequence(
    scene: Scene, seed: int, *, pano: bool, frames: int, size: tuple[int, int], pano_size: int
) -> list[Observation | ObservationGroup]:
    from gem_occ_ros.data.sim import iter_frames

    w, h = size
    return [
        f.observation
        for f in iter_frames(scene, seed, frames=frames, width=w, height=h, pano=pano, pano_size=pano_size)
    ]


def _evidence(obs_list: list[Observation | ObservationGroup], cfg: MapperConfig) -> list[list[LocalEvidence]]:
    from gem_occ_ros.predictor import get_predictor

    pred = get_predictor(cfg.predictor)
    out = []
    for o in obs_list:
        members = list(o) if isinstance(o, ObservationGroup) else [o]
        out.append([pred.predict(m.validate()) for m in members])
    return out


def _storey_of(z: np.ndarray, floors_z: list[float]) -> np.ndarray:
    return np.searchsorted(np.asarray(floors_z) - 0.3, z, side="right") - 1


def _explored_area(free_keys: np.ndarray, voxel: float, floors_z: list[float]) -> float:
    from gem_occ_ros.core.spatial_hash import unpack_keys

    ijk = unpack_keys(free_keys)
    st = _storey_of((ijk[:, 2] + 0.5) * voxel, floors_z)
    cols = np.unique(np.stack([ijk[:, 0], ijk[:, 1], st], axis=1), axis=0)
    return float(len(cols) * voxel * voxel)


def _time(fn: Callable[[], _T], repeat: int = 1) -> tuple[float, _T]:
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best * 1e3, out


def _agreement(scene: Scene, hier: HierarchicalMemory, voxel: float) -> dict[str, Any]:
    gt = scene.voxelize(voxel)
    pts = gt.grid.centers().reshape(-1, 3)
    rid = gt.room_ids.reshape(-1)
    sel = rid > 0
    pts, rid = pts[sel], rid[sel]
    seen = hier.query(pts).state == STATE_FREE
    pts, rid = pts[seen], rid[seen]
    own = hier.owner(pts)
    n = len(own)
    pairs = Counter(zip(own.tolist(), rid.tolist()))
    subs = {s for s, _ in pairs}
    rooms = {r for _, r in pairs}
    by_sub = {s: max((c, r) for (s2, r), c in pairs.items() if s2 == s) for s in subs}
    by_room = {r: max(c for (_, r2), c in pairs.items() if r2 == r) for r in rooms}
    purity = sum(c for c, _ in by_sub.values()) / n if n else float("nan")
    coverage = sum(by_room.values()) / n if n else float("nan")
    room_of = {s: r for s, (_, r) in by_sub.items() if s > 0}
    return {"purity": purity, "coverage": coverage, "room_of": room_of, "rooms_seen": sorted(rooms)}


def _adjacency(scene: Scene, graph: BuildingGraph, room_of: dict[int, int], rooms_seen: list[int]) -> dict[str, Any]:
    doors = [d for d in scene.doorways if d.rooms[0] in rooms_seen and d.rooms[1] in rooms_seen]
    true_pairs = {tuple(sorted(d.rooms)) for d in scene.doorways}
    edges = []
    for e in graph.edges:
        a, b = room_of.get(e.from_id), room_of.get(e.to_id)
        if a is None or b is None or a == b:
            continue
        edges.append((tuple(sorted((a, b))), e))
    found = {p for p, _ in edges}
    recovered = sum(1 for d in doors if tuple(sorted(d.rooms)) in found)
    through = 0
    for p, e in edges:
        if p not in true_pairs:
            through += 1
        elif e.opening:
            near = [
                np.linalg.norm(np.subtract(d.center[:2], e.doorway[:2]))
                for d in scene.doorways
                if tuple(sorted(d.rooms)) == p
            ]
            through += int(min(near) > 1.0)
    return {
        "doorways": len(doors),
        "recovered": recovered,
        "recall": recovered / len(doors) if doors else float("nan"),
        "edges": len(edges),
        "through_wall": through,
    }


def _local_boxes(evs: list[list[LocalEvidence]], k: int) -> list[tuple[np.ndarray, np.ndarray]]:
    idx = np.linspace(len(evs) // 4, len(evs) - 1, k).astype(int)
    out = []
    for i in idx:
        c = np.asarray(evs[i][0].T_world_cam)[:3, 3]
        out.append((c - np.array([3.0, 3.0, 1.5]), c + np.array([3.0, 3.0, 1.5])))
    return out


def run_building(scene: Scene, seed: int, *, label: str, pano: bool, frames: int, size: tuple[int, int],
                 pano_size: int, voxel: float, local_queries: int, config: MapperConfig) -> dict[str, Any]:  # fmt: skip
    """Map one simulated building with both memories; returns the row of the table."""
    from gem_occ_ros.data.metrics import observed_mask, occupancy_metrics
    from gem_occ_ros.hierarchy import deferred
    from gem_occ_ros.hierarchy.memory import HierarchicalMemory
    from gem_occ_ros.mapper import Mapper

    t0 = time.perf_counter()
    obs = _sequence(scene, seed, pano=pano, frames=frames, size=size, pano_size=pano_size)
    evs = _evidence(obs, config)
    # What the sequence's depth observed: a fixed mask for both memories (the "either map knows" mask moves
    # with each map). Depth only, the images are dropped.
    members = [o for g in obs for o in (list(g) if isinstance(g, ObservationGroup) else [g])]
    views = [(o.K, o.T_world_cam, o.depth) for o in members if o.depth is not None]
    del obs
    t_sim = time.perf_counter() - t0

    flat_cfg = replace(config, hierarchy=replace(config.hierarchy, enabled=False))
    flat = Mapper(flat_cfg)
    hier = Mapper(config)
    if not isinstance(hier.memory, HierarchicalMemory):
        raise InputError("bench building: the configuration's hierarchy is disabled (hierarchy.enabled: false)")
    f_ms, h_ms = [], []
    worker0 = sum(deferred.worker_cpu_ms().values())
    for group in evs:
        # The hierarchy's workers finish what they were given between its observations first: flat is
        # timed on cores they do not share (in a live node they run while it waits for the next frame).
        deferred.wait_idle()
        t = time.perf_counter()
        flat.integrate_evidence(group)
        f_ms.append(1e3 * (time.perf_counter() - t))
        t = time.perf_counter()
        hier.integrate_evidence(group)
        h_ms.append(1e3 * (time.perf_counter() - t))

    floors_z = sorted({r.lo[2] for r in scene.rooms if r.kind != "stairwell"})
    area = _explored_area(flat.memory.flat_arrays()[1]["keys"], config.mapper.free_voxel, floors_z)

    agree = _agreement(scene, hier.memory, voxel)
    graph = hier.submap_graph()
    if graph is None:
        raise InputError("bench building: the hierarchical memory gave no submap graph")
    adj = _adjacency(scene, graph, agree["room_of"], agree["rooms_seen"])

    lo, hi = scene.bounds(margin=0.1)
    q_flat, (shape, r_flat) = _time(lambda: flat.query_box(lo, hi, voxel), 2)
    q_hier, (_, r_hier) = _time(lambda: hier.query_box(lo, hi, voxel), 2)
    boxes = _local_boxes(evs, local_queries)
    # Interleaved per box (best of 2 each), so load on a shared machine hits both alike.
    lf, lh = [], []
    for b in boxes:
        lf.append(_time(partial(flat.query_box, b[0], b[1], 0.05), 2)[0])
        lh.append(_time(partial(hier.query_box, b[0], b[1], 0.05), 2)[0])
    l_flat, l_hier = float(np.median(lf)), float(np.median(lh))

    from gem_occ_ros.data.grid import GridSpec

    grid = GridSpec.make(lo, voxel, shape)
    gt = scene.voxelize(grid=grid).labels
    known = (r_flat.state != STATE_UNKNOWN) | (r_hier.state != STATE_UNKNOWN)
    m_flat = occupancy_metrics(r_flat.state, r_flat.label, gt, known=known)
    m_hier = occupancy_metrics(r_hier.state, r_hier.label, gt, known=known)
    seen = observed_mask(grid, views)
    s_flat = occupancy_metrics(r_flat.state, r_flat.label, gt, known=seen)
    s_hier = occupancy_metrics(r_hier.state, r_hier.label, gt, known=seen)

    lod_row = _level_of_detail(hier.memory, lo, hi) if config.hierarchy.lod_voxel > 0 else {}

    mb_flat = flat.memory_bytes() / 1e6
    mb_hier = hier.memory_bytes() / 1e6
    hs = hier.stats()["hierarchy"]
    return {
        "building": label,
        "rooms": len(scene.rooms),
        "doorways": len(scene.doorways),
        "frames": len(evs),
        "cameras": len(evs[0]),
        "explored_m2": round(area, 2),
        "submaps": hs["submaps"],
        "purity": round(agree["purity"], 4),
        "coverage": round(agree["coverage"], 4),
        "doorways_seen": adj["doorways"],
        "doorway_recall": round(adj["recall"], 4),
        "edges": adj["edges"],
        "edges_through_wall": adj["through_wall"],
        "gaussians_flat": flat.num_gaussians,
        "gaussians_hier": hier.num_gaussians,
        "mb_flat": round(mb_flat, 2),
        "mb_hier": round(mb_hier, 2),
        "mb_per_m2_flat": round(mb_flat / area, 4),
        "mb_per_m2_hier": round(mb_hier / area, 4),
        "mem_ratio": round(mb_hier / mb_flat, 3),
        "building_query_ms_flat": round(q_flat, 1),
        "building_query_ms_hier": round(q_hier, 1),
        "building_query_ratio": round(q_hier / q_flat, 3),
        "local_query_ms_flat": round(l_flat, 1),
        "local_query_ms_hier": round(l_hier, 1),
        "local_query_ratio": round(l_hier / l_flat, 3),
        "iou_flat": round(100 * m_flat.iou, 2),
        "iou_hier": round(100 * m_hier.iou, 2),
        "miou_flat": round(100 * m_flat.miou, 2),
        "miou_hier": round(100 * m_hier.miou, 2),
        "iou_seen_flat": round(100 * s_flat.iou, 2),
        "iou_seen_hier": round(100 * s_hier.iou, 2),
        "miou_seen_flat": round(100 * s_flat.miou, 2),
        "miou_seen_hier": round(100 * s_hier.miou, 2),
        "integrate_ms_flat": round(float(np.mean(f_ms)), 1),
        "integrate_ms_hier": round(float(np.mean(h_ms)), 1),
        "integrate_p95_ms_flat": round(float(np.percentile(f_ms, 95)), 1),
        "integrate_p95_ms_hier": round(float(np.percentile(h_ms, 95)), 1),
        "integrate_median_ms_flat": round(float(np.median(f_ms)), 1),
        "integrate_median_ms_hier": round(float(np.median(h_ms)), 1),
        "worker_cpu_ms_per_obs_hier": round((sum(deferred.worker_cpu_ms().values()) - worker0) / max(len(evs), 1), 2),
        "integrate_ms_series_flat": [round(v, 2) for v in f_ms],
        "integrate_ms_series_hier": [round(v, 2) for v in h_ms],
        "sim_s": round(t_sim, 1),
        **lod_row,
    }


LOD_FINE = 0.05
"""Resolution (m) of the exact fine answer the level-of-detail answer is scored against."""
LOD_OFF_LATTICE = np.array([0.02, 0.02, 0.02])
"""Shift (m) of the box that also scores the level-of-detail answer off the summaries' sample lattice."""


def _level_of_detail(hier: HierarchicalMemory, lo: np.ndarray, hi: np.ndarray) -> dict[str, Any]:
    """The whole building at ``lod_voxel`` from summaries and exactly, and exactly at ``LOD_FINE``: times
    (best of 2, interleaved) and the occupied-cell IoU of the summary answer against the fine answer
    max-pooled (the box is cut to whole coarse cells, so each holds exactly k^3 fine ones)."""
    from gem_occ_ros.labels import STATE_OCCUPIED

    v = hier.config.hierarchy.lod_voxel
    k = max(1, round(v / LOD_FINE))
    coarse = hier.query_box(lo, hi, v, exact=True)[0]
    hi = lo + np.asarray(coarse) * v
    refresh_integrate = hier.hierarchy_stats()["lod_refresh_ms"]
    # The first level-of-detail query recomputes the summaries gone stale while integrating (lod_refresh:
    # query), the next ones find them current.
    t_first = _time(lambda: hier.query_box(lo, hi, v))[0]
    t_lod, t_exact, t_fine = [], [], []
    for _ in range(2):
        t_lod.append(_time(lambda: hier.query_box(lo, hi, v))[0])
        t_exact.append(_time(lambda: hier.query_box(lo, hi, v, exact=True))[0])
        t_fine.append(_time(lambda: hier.query_box(lo, hi, LOD_FINE, exact=True))[0])
    shape, r_lod = hier.query_box(lo, hi, v)
    _, r_exact = hier.query_box(lo, hi, v, exact=True)
    fshape, r_fine = hier.query_box(lo, hi, LOD_FINE, exact=True)
    nx, ny, nz = shape
    fine_occ = (r_fine.state == STATE_OCCUPIED).reshape(fshape)[: nx * k, : ny * k, : nz * k]
    pooled = fine_occ.reshape(nx, k, ny, k, nz, k).any(axis=(1, 3, 5)).ravel()
    occ_lod = r_lod.state == STATE_OCCUPIED
    occ_exact = r_exact.state == STATE_OCCUPIED

    def iou(a: np.ndarray, b: np.ndarray) -> float:
        union = int(np.count_nonzero(a | b))
        return float(np.count_nonzero(a & b)) / union if union else float("nan")

    # The same box moved off the summaries' sample lattice: the exact answer samples other points.
    off = lo + LOD_OFF_LATTICE
    _, r_lod_off = hier.query_box(off, off + np.asarray(shape) * v, v)
    _, r_fine_off = hier.query_box(off, off + np.asarray(shape) * v, LOD_FINE, exact=True)
    fine_off = (r_fine_off.state == STATE_OCCUPIED).reshape(fshape)[: nx * k, : ny * k, : nz * k]
    pooled_off = fine_off.reshape(nx, k, ny, k, nz, k).any(axis=(1, 3, 5)).ravel()
    best_lod, best_exact, best_fine = min(t_lod), min(t_exact), min(t_fine)
    hs = hier.hierarchy_stats()
    return {
        "lod_voxel": v,
        "lod_refresh": hier.config.hierarchy.lod_refresh,
        "lod_first_query_ms": round(t_first, 1),
        "lod_query_ms": round(best_lod, 1),
        "lod_exact_query_ms": round(best_exact, 1),
        "lod_fine_query_ms": round(best_fine, 1),
        "lod_ratio_fine": round(best_lod / best_fine, 3),
        "lod_exact_ratio_fine": round(best_exact / best_fine, 3),
        "lod_iou_pooled": round(iou(occ_lod, pooled), 4),
        "lod_iou_exact": round(iou(occ_lod, occ_exact), 4),
        "lod_exact_iou_pooled": round(iou(occ_exact, pooled), 4),
        "lod_iou_pooled_off_lattice": round(iou(r_lod_off.state == STATE_OCCUPIED, pooled_off), 4),
        "lod_box_phase_m": [round(float(x), 4) for x in np.mod(lo, LOD_FINE)],
        "lod_state_agree": round(float(np.mean(r_lod.state == r_exact.state)), 4),
        "lod_occupied_cells": int(np.count_nonzero(occ_lod)),
        "lod_pooled_occupied_cells": int(np.count_nonzero(pooled)),
        "lod_mb": round(hs["lod_bytes"] / 1e6, 2),
        "lod_refresh_ms_per_obs": round(refresh_integrate / max(hier.frames, 1), 2),
        "lod_refresh_ms_first_query": round(hs["lod_refresh_ms"] - refresh_integrate, 1),
    }


_COLUMNS = [
    ("building", "building"), ("rooms", "rooms"), ("submaps", "submaps"), ("purity", "purity"),
    ("coverage", "coverage"), ("doorway_recall", "door rec."), ("edges_through_wall", "thru wall"),
    ("mb_per_m2_flat", "MB/m2 flat"), ("mb_per_m2_hier", "MB/m2 hier"), ("mem_ratio", "mem x"),
    ("local_query_ms_flat", "local q flat"), ("local_query_ms_hier", "local q hier"), ("local_query_ratio", "q x"),
    ("building_query_ms_flat", "bldg q flat"), ("building_query_ms_hier", "bldg q hier"),
    ("iou_flat", "IoU flat"), ("iou_hier", "IoU hier"), ("miou_flat", "mIoU flat"), ("miou_hier", "mIoU hier"),
    ("iou_seen_flat", "IoU seen flat"), ("iou_seen_hier", "IoU seen hier"),
    ("integrate_ms_flat", "int ms flat"), ("integrate_ms_hier", "int ms hier"),
    ("integrate_median_ms_flat", "med flat"), ("integrate_median_ms_hier", "med hier"),
    ("integrate_p95_ms_flat", "p95 flat"), ("integrate_p95_ms_hier", "p95 hier"),
]  # fmt: skip


_LOD_COLUMNS = [
    ("building", "building"), ("lod_first_query_ms", "lod first q ms"), ("lod_query_ms", "lod q ms"),
    ("lod_exact_query_ms", "exact q ms"),
    ("lod_fine_query_ms", f"{LOD_FINE} q ms"), ("lod_ratio_fine", "lod / fine"),
    ("lod_exact_ratio_fine", "exact / fine"), ("lod_iou_pooled", "IoU vs pooled"),
    ("lod_exact_iou_pooled", "exact IoU vs pooled"), ("lod_iou_pooled_off_lattice", "IoU off lattice"),
    ("lod_mb", "lod MB"),
    ("lod_refresh_ms_per_obs", "refresh ms/obs"),
]  # fmt: skip


def _table(rows: list[dict[str, Any]], columns: list[tuple[str, str]] = _COLUMNS) -> str:
    heads = [h for _, h in columns]
    cells = [[str(r[k]) for k, _ in columns] for r in rows]
    widths = [max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(heads)]
    line = " | ".join(h.ljust(w) for h, w in zip(heads, widths))
    sep = "-|-".join("-" * w for w in widths)
    body = [" | ".join(c[i].ljust(widths[i]) for i in range(len(heads))) for c in cells]
    return "\n".join([line, sep, *body])


PLOT_WINDOW = 50
"""Observations per running median in the ms-per-observation plot."""


def plot_series(rows: list[dict[str, Any]], path: Path) -> None:
    """Integrate ms per observation against observations, both memories, one line pair per building."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.0, 4.0), dpi=100)
    for i, r in enumerate(rows):
        colour = f"C{i}"
        for kind, style in (("flat", "--"), ("hier", "-")):
            ms = np.asarray(r[f"integrate_ms_series_{kind}"], dtype=float)
            w = min(PLOT_WINDOW, len(ms))
            # Trailing window, the first w observations sharing one: a first frame that compiles kernels
            # does not dominate the start of the curve.
            med = np.array([np.median(ms[max(0, j - w + 1) : max(j + 1, w)]) for j in range(len(ms))])
            ax.plot(np.arange(1, len(ms) + 1), med, style, color=colour, lw=1.2,
                    label=f"{r['building']} ({r['rooms']} rooms) {kind}")  # fmt: skip
    ax.set_xlabel("observations integrated")
    ax.set_ylabel(f"integrate ms / observation (running median of {PLOT_WINDOW})")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


def main(args: argparse.Namespace) -> int:
    from gem_occ_ros.data.sim import make_scene

    config = MapperConfig.from_yaml(args.config) if args.config else MapperConfig()
    try:
        seeds = [int(s) for s in str(args.seeds).split(",") if s]
        floors = [int(f) for f in str(args.floors).split(",") if f]
        sizes: list[int | None] = [int(r) for r in str(args.rooms_per_side).split(",") if r] or [None]
        w, h = (int(v) for v in str(args.size).lower().split("x"))
    except ValueError as exc:
        raise InputError(f"bad --seeds / --floors / --rooms-per-side / --size: {exc}") from exc
    rows = []
    for seed, fl, rps in ((s, f, r) for s in seeds for f in floors for r in sizes):
        scene = make_scene("building", seed, floors=fl, rooms_per_side=rps)
        runs = [(False, args.frames)] + ([(True, args.pano_frames)] if args.pano else [])
        for pano, n in runs:
            name = f"b{seed}-{fl}fl{'' if rps is None else f'-{2 * rps}r'}-{'pano' if pano else 'persp'}"
            row = run_building(
                scene, seed, label=name, pano=pano, frames=n, size=(w, h), pano_size=args.pano_size,
                voxel=args.voxel, local_queries=args.local_queries, config=config,
            )  # fmt: skip
            rows.append(row)
            print(f"{name}: done ({row['sim_s']} s simulation)", flush=True)
    print(_table(rows))
    lod_rows = [r for r in rows if "lod_query_ms" in r]
    if lod_rows:
        print(_table(lod_rows, _LOD_COLUMNS))
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"rows": rows}))
    print(f"wrote {out}")
    if args.plot:
        earlier = [r for f in str(args.plot_also).split(",") if f for r in json.loads(Path(f).read_text())["rows"]]
        plot_series(earlier + rows, Path(args.plot))
        print(f"wrote {args.plot}")
    return 0
