"""BuildingGraph: plain data that round-trips through dicts (gem_occ_ros/hierarchy/graph.py)."""

from __future__ import annotations

import numpy as np

from gem_occ_ros.hierarchy.graph import BuildingGraph, GraphEdge, SubmapNode


def _graph() -> BuildingGraph:
    def node(i, lo, hi, floor, active):
        a = np.eye(4)
        a[:3, 3] = 0.5 * (np.asarray(lo) + np.asarray(hi))
        return SubmapNode(i, lo, hi, 1000 * i, a, floor, 12.5, 3_000_000_123, active)

    nodes = [
        node(1, (0, 0, 0), (4, 4, 2.6), 0, False),
        node(2, (4.1, 0, 0), (8, 4, 2.6), 0, True),
        node(5, (0, 0, 2.9), (4, 4, 5.5), 1, False),
    ]
    edges = [GraphEdge(1, 2, (4.05, 2.0, 1.0), 3, True), GraphEdge(1, 5, (1.0, 1.0, 2.8), 1, False)]
    return BuildingGraph(nodes, edges, active_submap=2)


def test_graph_dict_round_trip():
    g = _graph()
    assert BuildingGraph.from_dict(g.to_dict()).to_dict() == g.to_dict()
    assert g.adjacency() == {(1, 2), (1, 5)}
    assert g.node(5).floor_level == 1
