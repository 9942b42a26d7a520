"""The building graph of the hierarchical memory: camera crossings, openings, floor levels, the graph itself.

Edges come from two sources: openings the segmentation finds between two submaps, and camera crossings
from one submap to another over observed free space (:func:`traversal`). The data types are in
``hierarchy.graph``.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np

from gem_occ_ros.hierarchy.graph import BuildingGraph, GraphEdge, SubmapNode
from gem_occ_ros.hierarchy.queries import empty_result, with_free
from gem_occ_ros.hierarchy.segmentation import Segmentation
from gem_occ_ros.hierarchy.state import HierarchyState
from gem_occ_ros.labels import STATE_FREE

__all__ = ["submap_graph", "track_camera", "traversal", "update_edges", "update_levels"]


def _point(p: np.ndarray) -> tuple[float, float, float]:
    return (float(p[0]), float(p[1]), float(p[2]))


def track_camera(s: HierarchyState, cam: np.ndarray) -> None:
    """Follow the camera (position ``cam`` (3,)) into its submap, counting a crossing from the previous one."""
    sid = int(s.owner(cam[None])[0])
    if sid > 0 and sid in s.submaps:
        prev = s.current
        if prev and prev != sid and prev in s.submaps and s.last_cam is not None:
            traversal(s, prev, sid, s.last_cam, cam)
        s.current = sid
        s.submaps[sid].last_touch = s.frames
    s.last_cam = cam.copy()


def traversal(s: HierarchyState, a: int, b: int, p: np.ndarray, q: np.ndarray) -> None:
    """Count a camera crossing from submap ``a`` to ``b`` (positions p -> q).

    The straight path is followed (0.1 m steps): a jump between far viewpoints (panoramas 1-2 m apart)
    can cross a third submap, e.g. a room -> the corridor -> the room opposite, so the crossing counts
    on each consecutive pair of submaps along it, not on (a, b). A pair gets a new edge only when the
    path is observed free space.
    """
    n = max(2, int(np.ceil(np.linalg.norm(q - p) / 0.1)) + 1)
    samples = p + np.linspace(0.0, 1.0, n)[:, None] * (q - p)
    own = s.owner(samples)
    own[0], own[-1] = a, b
    seq = [(int(own[0]), 0)]
    for i in range(1, n):
        o = int(own[i])
        if o > 0 and o != seq[-1][0]:
            seq.append((o, i))
    free = None
    for (u, _), (v, i) in itertools.pairwise(seq):
        key = (min(u, v), max(u, v))
        e = s.edges.get(key)
        if e is None:
            if free is None:
                free = with_free(s, empty_result(n), samples).state.mean() >= 0.8 * STATE_FREE
            if not free or u not in s.submaps or v not in s.submaps:
                continue
            e = GraphEdge(key[0], key[1], _point(0.5 * (samples[i - 1] + samples[i])))
            s.edges[key] = e
        e.traversals += 1


def update_edges(s: HierarchyState, seg: Segmentation, label_to_id: np.ndarray) -> None:
    """Edges after segmentation ``seg`` (labels -> submap ids ``label_to_id``): its openings, and the
    crossings that still lie on the boundary of their two submaps."""
    seen = set()
    for op in seg.openings:
        a, b = int(label_to_id[op.labels[0]]), int(label_to_id[op.labels[1]])
        if a == b or a not in s.submaps or b not in s.submaps:
            continue
        key = (min(a, b), max(a, b))
        e = s.edges.get(key)
        if e is None:
            e = s.edges[key] = GraphEdge(key[0], key[1], _point(op.center))
        e.doorway = _point(op.center)
        e.opening = True
        seen.add(key)
    r = 0.5 * s.hcfg.door_width + seg.voxel
    steps = np.arange(-r, r + 1e-9, seg.voxel)
    around = np.stack(np.meshgrid(steps, steps, steps, indexing="ij"), axis=-1).reshape(-1, 3)
    for key in list(s.edges):
        e = s.edges[key]
        if key not in seen and e.opening:
            e.opening = False
        if not e.opening and e.traversals:
            # A crossing seen under an earlier segmentation (a room not yet cut from its neighbour) must
            # still lie on the boundary of the two submaps; else it was an artifact and the edge goes.
            lab = seg.lookup(np.asarray(e.doorway, float) + around)
            near = set(label_to_id[np.minimum(lab, len(label_to_id) - 1)].tolist())
            if not {key[0], key[1]} <= near:
                e.traversals = 0
        if not e.opening and e.traversals == 0:
            del s.edges[key]


def update_levels(s: HierarchyState) -> None:
    """Floor level of every submap: floors closer than ``level_tolerance`` share a level."""
    zs = sorted(sm.floor_z for sm in s.submaps.values())
    levels: list[float] = []
    for z in zs:
        if not levels or z - levels[-1] > s.hcfg.level_tolerance:
            levels.append(z)
    for sm in s.submaps.values():
        sm.floor_level = int(np.argmin([abs(sm.floor_z - z) for z in levels])) if levels else 0


def submap_graph(s: HierarchyState) -> BuildingGraph:
    """The building graph: one node per submap, one edge per opening / traversal."""
    nodes = []
    counts = np.bincount(s.owner(s.cache.mu), minlength=s.next_id) if s.cache.n else None
    for sid in sorted(s.submaps):
        sm = s.submaps[sid]
        n = sm.gaussians.n if sm.gaussians is not None else (int(counts[sid]) if counts is not None else 0)
        anchor = np.eye(4)
        anchor[:3, 3] = sm.anchor_point
        nodes.append(
            SubmapNode(
                id=sid,
                bounds_min=_point(sm.lo),
                bounds_max=_point(sm.hi),
                num_gaussians=n,
                anchor=anchor,
                floor_level=sm.floor_level,
                explored_area=sm.area,
                last_update_ns=sm.last_update_ns,
                active=sm.active,
            )
        )
    edges = [dataclasses.replace(e) for _, e in sorted(s.edges.items())]
    return BuildingGraph(nodes, edges, s.current)
