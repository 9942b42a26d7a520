"""msg_adapters.markers: the building graph's MarkerArray, rclpy and rosbags alike."""

from __future__ import annotations

import array
from typing import Any

import numpy as np
import pytest
from graph_sample import sample_graph
from rosbags.typesys import Stores, get_typestore

import msg_adapters as ma
from gem_occ_ros.hierarchy.graph import GraphEdge, SubmapNode

STAMP_NS = 7 * 10**9 + 500_000_000
T = "visualization_msgs/msg/MarkerArray"
CUBE, TEXT, LINE_LIST, ADD, DELETEALL = 1, 9, 5, 0, 3


def assert_same(a: Any, b: Any, path: str = "markers") -> None:
    """Every field of rclpy message ``a`` equals the one of rosbags message ``b``, recursing into sub-messages."""
    fields = getattr(type(a), "get_fields_and_field_types", None)
    if isinstance(a, list | tuple | array.array | np.ndarray):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{path}[{i}]")
    elif fields is not None:
        assert b.__msgtype__.endswith(f"/{type(a).__name__}"), path
        for name in fields():
            assert_same(getattr(a, name), getattr(b, name), f"{path}.{name}")
    else:
        assert type(a) is type(b) and a == b, f"{path}: {a!r} != {b!r}"


def test_rclpy_and_rosbags_builds_of_one_graph_agree_field_by_field(typestore, to_rosbags):
    g = sample_graph()
    stamp = ma.ns_to_stamp(STAMP_NS)
    rclpy_msg = ma.graph_markers(g.nodes, g.edges, stamp=stamp, frame_id="map")
    rosbags_msg = ma.graph_markers(g.nodes, g.edges, stamp=stamp, frame_id="map", msg_type=typestore)
    assert type(rclpy_msg).__module__.startswith("visualization_msgs.msg")
    assert rosbags_msg.__msgtype__ == T
    assert_same(rclpy_msg, rosbags_msg)
    # On the wire too: rclpy's CDR read by rosbags equals rosbags' own round trip (float32 fields rounded alike).
    wire = typestore.deserialize_cdr(typestore.serialize_cdr(rosbags_msg, T), T)
    assert repr(to_rosbags(rclpy_msg, T)) == repr(wire)


def test_markers_of_the_sample_graph(flavour):
    g = sample_graph()
    msg = flavour.wire(
        ma.graph_markers(g.nodes, g.edges, stamp=STAMP_NS / 1e9, frame_id="map", msg_type=flavour.msg_type)
    )
    m = msg.markers
    assert [(x.ns, x.id, x.type, x.action) for x in m] == [
        ("gem_occ", 0, 0, DELETEALL),
        ("gem_occ/submaps", 1, CUBE, ADD),
        ("gem_occ/labels", 1, TEXT, ADD),
        ("gem_occ/submaps", 2, CUBE, ADD),
        ("gem_occ/labels", 2, TEXT, ADD),
        ("gem_occ/submaps", 5, CUBE, ADD),
        ("gem_occ/labels", 5, TEXT, ADD),
        ("gem_occ/edges", 0, LINE_LIST, ADD),
    ]
    assert all(x.header.frame_id == "map" and ma.stamp_to_ns(x.header.stamp) == STAMP_NS for x in m)
    assert all((x.pose.orientation.x, x.pose.orientation.w) == (0.0, 1.0) for x in m)
    box = m[3]  # submap 2, the active one: (4.1, 0, 0)..(8, 4, 2.6)
    assert (box.pose.position.x, box.pose.position.y, box.pose.position.z) == (6.05, 2.0, 1.3)
    assert (box.scale.x, box.scale.y, box.scale.z) == pytest.approx((3.9, 4.0, 2.6))
    assert (box.color.r, box.color.g, box.color.b) == pytest.approx((0.2, 0.6, 1.0))
    assert box.color.a == pytest.approx(0.35) and m[1].color.a == pytest.approx(0.12) == m[5].color.a
    label = m[6]
    assert label.text == "submap 5: 5000 Gaussians"
    assert (label.pose.position.x, label.pose.position.z) == (2.0, 5.8) and label.scale.z == pytest.approx(0.3)
    lines = m[7]
    assert lines.scale.x == pytest.approx(0.05)
    assert [(p.x, p.y, p.z) for p in lines.points] == [
        (2.0, 2.0, 1.3), (4.05, 2.0, 1.0), (4.05, 2.0, 1.0), (6.05, 2.0, 1.3),  # 1 -> door -> 2
        (2.0, 2.0, 1.3), (1.0, 1.0, 2.8), (1.0, 1.0, 2.8), (2.0, 2.0, 4.2),  # 1 -> stairs -> 5
    ]  # fmt: skip


def test_edges_to_absent_submaps_are_skipped_and_flat_boxes_still_draw(typestore):
    flat = SubmapNode(np.int64(7), (1.0, 1.0, 1.0), (3.0, 1.0, 1.0), np.int64(3))
    edges = [GraphEdge(7, 9, (0.0, 0.0, 0.0)), GraphEdge(7, 7, np.array([2.0, 1.0, 1.5]))]
    m = ma.graph_markers([flat], edges, stamp=None, frame_id="map", msg_type=typestore).markers
    assert (m[1].scale.x, m[1].scale.y, m[1].scale.z) == (2.0, 0.01, 0.01)
    assert m[2].text == "submap 7: 3 Gaussians"
    assert [(p.x, p.y, p.z) for p in m[3].points] == [
        (2.0, 1.0, 1.0),
        (2.0, 1.0, 1.5),
        (2.0, 1.0, 1.5),
        (2.0, 1.0, 1.0),
    ]
    without_edges = ma.graph_markers([flat], [], stamp=None, frame_id="map", msg_type=typestore).markers
    assert [x.ns for x in without_edges] == ["gem_occ", "gem_occ/submaps", "gem_occ/labels"]
    (only,) = ma.graph_markers([], [], stamp=None, frame_id="map", msg_type=typestore).markers
    assert only.action == DELETEALL


def test_a_marker_array_class_builds_its_flavour(typestore):
    g = sample_graph()
    cls = typestore.types[T]
    msg = ma.graph_markers(g.nodes, g.edges, stamp=None, frame_id="map", msg_type=cls)
    assert isinstance(msg, cls)
    # Jazzy's MarkerArray class is the one of the distro it first appeared in; so is the Marker found next to it.
    owner = get_typestore(Stores.ROS2_DASHING)
    back = owner.deserialize_cdr(owner.serialize_cdr(msg, T), T)
    assert [(x.ns, x.id, x.type, x.text) for x in back.markers] == [(x.ns, x.id, x.type, x.text) for x in msg.markers]
    with pytest.raises(ma.AdapterError, match="msg_type"):
        ma.graph_markers(g.nodes, g.edges, stamp=None, frame_id="map", msg_type=typestore.types["std_msgs/msg/Header"])


def test_bad_graphs_are_refused_as_adapter_errors(typestore):
    bad = SubmapNode(1, (0.0, 0.0), (1.0, 1.0, 1.0), 0)  # two coordinates
    with pytest.raises(ma.AdapterError, match="graph"):
        ma.graph_markers([bad], [], stamp=None, frame_id="map", msg_type=typestore)
