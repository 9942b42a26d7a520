"""gem_occ/submap_graph and its MarkerArray, built from the building graph's nodes and edges."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

import msg_adapters as ma
from gem_occ_interfaces.msg import Submap, SubmapEdge, SubmapGraph
from gem_occ_ros.hierarchy.graph import GraphEdge, SubmapNode

if TYPE_CHECKING:
    from builtin_interfaces.msg import Time

__all__ = ["graph_markers", "submap_graph_msg"]


def _point(v: Sequence[float]) -> Point:
    return Point(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def submap_graph_msg(
    submaps: Sequence[SubmapNode],
    edges: Sequence[GraphEdge],
    *,
    active: int | None = None,
    frame_id: str,
    stamp: Time,
) -> SubmapGraph:
    """SubmapGraph from the building graph's nodes and edges.

    ``active`` is the submap the camera is in (default: the last submap flagged active).
    """
    msg = SubmapGraph()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    for s in submaps:
        m = Submap()
        m.id = int(s.id)
        m.anchor = ma.matrix_to_pose(np.asarray(s.anchor, dtype=np.float64))
        m.bounds_min, m.bounds_max = _point(s.bounds_min), _point(s.bounds_max)
        m.floor_level = int(s.floor_level)
        m.explored_area = float(s.explored_area)
        m.num_gaussians = int(s.num_gaussians)
        m.last_update = ma.ns_to_stamp(int(s.last_update_ns))
        m.active = bool(s.active)
        msg.submaps.append(m)
        if m.active and active is None:
            msg.active_submap = m.id
    if active is not None:
        msg.active_submap = int(active)
    for e in edges:
        msg.edges.append(
            SubmapEdge(
                from_id=int(e.from_id),
                to_id=int(e.to_id),
                doorway=_point(e.doorway),
                traversals=int(e.traversals),
            )
        )
    return msg


def graph_markers(graph: SubmapGraph) -> MarkerArray:
    """Boxes for the submaps (active one brighter), labels, and lines through the doorways of the edges."""
    out = MarkerArray()
    # DELETEALL first: submaps that disappeared (reset, load) leave no stale boxes in RViz.
    out.markers.append(Marker(header=graph.header, ns="gem_occ", action=Marker.DELETEALL))
    centres: dict[int, Point] = {}
    for s in graph.submaps:
        lo = np.array([s.bounds_min.x, s.bounds_min.y, s.bounds_min.z])
        hi = np.array([s.bounds_max.x, s.bounds_max.y, s.bounds_max.z])
        c = 0.5 * (lo + hi)
        centres[s.id] = _point(c)
        box = Marker(header=graph.header, ns="gem_occ/submaps", id=int(s.id), type=Marker.CUBE, action=Marker.ADD)
        box.pose.position = _point(c)
        box.pose.orientation.w = 1.0
        size = np.maximum(hi - lo, 0.01)
        box.scale.x, box.scale.y, box.scale.z = (float(v) for v in size)
        box.color = ColorRGBA(r=0.2, g=0.6, b=1.0, a=0.35 if s.active else 0.12)
        out.markers.append(box)
        text = Marker(header=graph.header, ns="gem_occ/labels", id=int(s.id), type=Marker.TEXT_VIEW_FACING)
        text.pose.position = _point((c[0], c[1], hi[2] + 0.3))
        text.pose.orientation.w = 1.0
        text.scale.z = 0.3
        text.color = ColorRGBA(r=1.0, g=1.0, b=1.0, a=1.0)
        text.text = f"submap {s.id}: {s.num_gaussians} Gaussians"
        out.markers.append(text)
    if graph.edges:
        lines = Marker(header=graph.header, ns="gem_occ/edges", id=0, type=Marker.LINE_LIST, action=Marker.ADD)
        lines.pose.orientation.w = 1.0
        lines.scale.x = 0.05
        lines.color = ColorRGBA(r=1.0, g=0.8, b=0.1, a=1.0)
        for e in graph.edges:
            a, b = centres.get(e.from_id), centres.get(e.to_id)
            if a is not None and b is not None:
                lines.points += [a, e.doorway, e.doorway, b]
        out.markers.append(lines)
    return out
