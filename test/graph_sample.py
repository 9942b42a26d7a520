"""A small building graph (three submaps on two floors, two edges) shared by the graph tests."""

from __future__ import annotations

import numpy as np

from gem_occ_ros.hierarchy.graph import BuildingGraph, GraphEdge, SubmapNode


def sample_graph() -> BuildingGraph:
    """Submaps 1 and 2 on floor 0 (2 active), 5 above 1; edges 1-2 (an opening) and 1-5 (stairs)."""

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
