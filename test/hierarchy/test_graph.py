"""BuildingGraph: plain data that round-trips through dicts (gem_occ_ros/hierarchy/graph.py)."""

from __future__ import annotations

from graph_sample import sample_graph

from gem_occ_ros.hierarchy.graph import BuildingGraph


def test_graph_dict_round_trip():
    g = sample_graph()
    assert BuildingGraph.from_dict(g.to_dict()).to_dict() == g.to_dict()
    assert g.adjacency() == {(1, 2), (1, 5)}
    assert g.node(5).floor_level == 1
