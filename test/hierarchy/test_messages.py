"""BuildingGraph -> SubmapGraph / MarkerArray messages (gem_occ_ros/hierarchy/messages.py)."""

from __future__ import annotations

import numpy as np
import pytest

from gem_occ_ros.hierarchy.graph import BuildingGraph, GraphEdge, SubmapNode
from gem_occ_ros.hierarchy.messages import default_msg_types, to_marker_array, to_submap_graph_msg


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


@pytest.fixture(scope="module")
def msg_types():
    try:
        return default_msg_types()
    except ImportError as exc:
        pytest.skip(f"ROS message packages not importable: {exc}")


def test_submap_graph_message_is_well_formed(msg_types):
    g = _graph()
    msg = to_submap_graph_msg(g, stamp=7_500_000_000, frame_id="map", msg_types=msg_types)
    assert type(msg).__name__ == "SubmapGraph"
    assert msg.header.frame_id == "map"
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (7, 500_000_000)
    assert msg.active_submap == 2
    assert [s.id for s in msg.submaps] == [1, 2, 5]
    s = msg.submaps[2]
    assert s.floor_level == 1 and s.num_gaussians == 5000 and not s.active
    assert (s.bounds_min.z, s.bounds_max.z) == (2.9, 5.5)
    assert abs(s.anchor.orientation.w - 1.0) < 1e-9 and s.anchor.position.x == 2.0
    assert (s.last_update.sec, s.last_update.nanosec) == (3, 123)
    ids = {s.id for s in msg.submaps}
    assert all(e.from_id in ids and e.to_id in ids for e in msg.edges)
    assert (msg.edges[0].traversals, msg.edges[0].doorway.x) == (3, 4.05)
    # Serializable as a ROS message.
    from rclpy.serialization import deserialize_message, serialize_message

    back = deserialize_message(serialize_message(msg), type(msg))
    assert back == msg


def test_marker_array_is_well_formed(msg_types):
    ma = to_marker_array(_graph(), stamp=1.25, frame_id="map", msg_types=msg_types)
    Marker = msg_types["Marker"]
    ms = ma.markers
    assert ms[0].action == Marker.DELETEALL
    adds = ms[1:]
    assert len({m.id for m in adds}) == len(adds)
    assert all(m.header.frame_id == "map" and m.action == Marker.ADD for m in adds)
    cubes = [m for m in adds if m.type == Marker.CUBE]
    texts = [m for m in adds if m.type == Marker.TEXT_VIEW_FACING]
    lines = [m for m in adds if m.type == Marker.LINE_LIST]
    assert len(cubes) == 3 and len(texts) == 3 and len(lines) == 1
    assert all(m.scale.x > 0 and m.scale.y > 0 and m.scale.z > 0 and 0 < m.color.a <= 1 for m in cubes)
    assert len(lines[0].points) == 4 * 2
    assert all(t.text for t in texts)
    from rclpy.serialization import serialize_message

    assert serialize_message(ma)


def test_conversion_takes_message_classes_as_arguments():
    # Any classes with keyword constructors work (rosbags-style); no ROS import needed.
    class Msg:
        def __init__(self, **kw):
            self.__dict__.update(kw)

    names = ("SubmapGraph", "Submap", "SubmapEdge", "Header", "Time", "Pose", "Point", "Quaternion")
    msg = to_submap_graph_msg(_graph(), stamp=5, frame_id="m", msg_types=dict.fromkeys(names, Msg))
    assert len(msg.submaps) == 3 and msg.header.stamp.nanosec == 5
    with pytest.raises(KeyError):
        to_submap_graph_msg(_graph(), stamp=0, frame_id="m", msg_types={"Submap": Msg})


def test_graph_dict_round_trip():
    g = _graph()
    assert BuildingGraph.from_dict(g.to_dict()).to_dict() == g.to_dict()
    assert g.adjacency() == {(1, 2), (1, 5)}
    assert g.node(5).floor_level == 1
