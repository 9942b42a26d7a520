"""The building graph as the node publishes it: gem_occ/submap_graph and its MarkerArray (gem_occ_ros/ros/graph.py)."""

from __future__ import annotations

from builtin_interfaces.msg import Time
from graph_sample import sample_graph
from rclpy.serialization import deserialize_message, serialize_message
from visualization_msgs.msg import Marker

import msg_adapters as ma
from gem_occ_ros.hierarchy.graph import BuildingGraph
from gem_occ_ros.ros.graph import graph_markers, submap_graph_msg


def _msg(g: BuildingGraph):
    return submap_graph_msg(
        g.nodes, g.edges, active=g.active_submap, frame_id="map", stamp=Time(sec=7, nanosec=500_000_000)
    )


def test_submap_graph_message_of_a_building_graph_is_well_formed():
    msg = _msg(sample_graph())
    assert type(msg).__name__ == "SubmapGraph"
    assert msg.header.frame_id == "map"
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (7, 500_000_000)
    assert msg.active_submap == 2
    assert [s.id for s in msg.submaps] == [1, 2, 5]
    s = msg.submaps[2]
    assert s.floor_level == 1 and s.num_gaussians == 5000 and not s.active
    assert s.explored_area == 12.5
    assert (s.bounds_min.z, s.bounds_max.z) == (2.9, 5.5)
    assert abs(s.anchor.orientation.w - 1.0) < 1e-9 and s.anchor.position.x == 2.0
    assert (s.last_update.sec, s.last_update.nanosec) == (3, 123)
    ids = {s.id for s in msg.submaps}
    assert all(e.from_id in ids and e.to_id in ids for e in msg.edges)
    assert (msg.edges[0].traversals, msg.edges[0].doorway.x) == (3, 4.05)
    assert deserialize_message(serialize_message(msg), type(msg)) == msg


def test_active_submap_defaults_to_the_one_flagged_active():
    g = sample_graph()
    msg = submap_graph_msg(g.nodes, g.edges, frame_id="map", stamp=Time())
    assert msg.active_submap == 2


def test_marker_array_of_a_building_graph_is_well_formed():
    markers = graph_markers(_msg(sample_graph())).markers
    assert markers[0].action == Marker.DELETEALL
    adds = markers[1:]
    assert len({(m.ns, m.id) for m in adds}) == len(adds)
    assert all(m.header.frame_id == "map" and m.action == Marker.ADD for m in adds)
    cubes = [m for m in adds if m.type == Marker.CUBE]
    texts = [m for m in adds if m.type == Marker.TEXT_VIEW_FACING]
    lines = [m for m in adds if m.type == Marker.LINE_LIST]
    assert len(cubes) == 3 and len(texts) == 3 and len(lines) == 1
    assert all(m.scale.x > 0 and m.scale.y > 0 and m.scale.z > 0 and 0 < m.color.a <= 1 for m in cubes)
    active = {m.id: m.color.a for m in cubes}
    assert active[2] > active[1] == active[5]
    assert len(lines[0].points) == 4 * 2
    assert all(t.text for t in texts)
    assert serialize_message(graph_markers(_msg(sample_graph())))


def test_markers_of_the_graph_message_are_those_of_the_building_graph():
    g = sample_graph()
    msg = _msg(g)
    direct = ma.graph_markers(g.nodes, g.edges, stamp=msg.header.stamp, frame_id="map")
    assert graph_markers(msg) == direct
    assert all(m.header == msg.header for m in direct.markers)
