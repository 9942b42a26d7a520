"""gem_occ/submap_graph from the building graph's nodes and edges, and its MarkerArray (drawn by msg_adapters)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from geometry_msgs.msg import Point
from visualization_msgs.msg import MarkerArray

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
    """The MarkerArray of a SubmapGraph message (see :func:`msg_adapters.graph_markers`), stamped as the graph."""
    return ma.graph_markers(graph.submaps, graph.edges, stamp=graph.header.stamp, frame_id=graph.header.frame_id)
