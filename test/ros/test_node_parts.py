"""Pieces of the node: map_dir confinement, graph messages, parameter descriptors, service error answers, the
client's bounded output buffers."""

from __future__ import annotations

import numpy as np
import pytest

from gem_occ_ros.config import MapperConfig
from gem_occ_ros.errors import InputError
from gem_occ_ros.hierarchy.graph import GraphEdge, SubmapNode
from gem_occ_ros.ros.graph import graph_markers, submap_graph_msg
from gem_occ_ros.ros.params import descriptor_for
from gem_occ_ros.ros.services import resolve_map_path, service_callback


def test_map_paths_are_confined_to_map_dir(tmp_path):
    root = tmp_path / "maps"
    root.mkdir()
    assert resolve_map_path(root, "a/b.gemocc") == root / "a" / "b.gemocc"
    assert resolve_map_path(root, str(root / "x.gemocc")) == root / "x.gemocc"
    (root / "link").symlink_to(tmp_path)
    for bad in ("../x", "/etc/passwd", "a/../../x", "", "link/x", "."):
        with pytest.raises(InputError):
            resolve_map_path(root, bad)


def test_graph_message_and_markers():
    node = SubmapNode(2, (0, 0, 0), (4, 3, 2.5), 7, np.eye(4), last_update_ns=1_500_000_000, active=True)
    other = SubmapNode(5, (4, 0, 0), (8, 3, 2.5), 1, np.eye(4))
    edge = GraphEdge(2, 5, (4, 1.5, 1), traversals=3)
    msg = submap_graph_msg([node, other], [edge], active=2, frame_id="map", stamp=_stamp())
    assert msg.active_submap == 2 and [s.id for s in msg.submaps] == [2, 5]
    assert msg.submaps[0].last_update.sec == 1 and msg.submaps[0].last_update.nanosec == 500_000_000
    assert msg.edges[0].traversals == 3 and msg.edges[0].doorway.x == 4.0
    markers = graph_markers(msg).markers
    assert markers[0].action == markers[0].DELETEALL
    assert sum(m.ns == "gem_occ/submaps" for m in markers) == 2
    (lines,) = [m for m in markers if m.ns == "gem_occ/edges"]
    assert len(lines.points) == 4


def _stamp():
    from builtin_interfaces.msg import Time

    return Time(sec=3, nanosec=0)


def test_descriptors_carry_ranges_and_choices():
    specs = {s.name: s for s in MapperConfig().iter_parameters()}
    d = descriptor_for(specs["node.queue_size"])
    assert d.read_only and d.integer_range[0].from_value == 1 and d.integer_range[0].to_value == 1000
    d = descriptor_for(specs["publish_rate"])
    assert d.floating_point_range[0].to_value == 100.0
    assert "topic, odom, tf" in descriptor_for(specs["pose_source"]).additional_constraints
    assert descriptor_for(specs["cameras"]).type == 9  # STRING_ARRAY


class _Log:
    def __init__(self) -> None:
        self.errors: list[str] = []

    def error(self, msg: str) -> None:
        self.errors.append(msg)


def test_a_service_that_raises_answers_success_false_naming_the_error():
    from std_srvs.srv import Trigger

    from gem_occ_interfaces.srv import QueryOccupancy, SaveMap

    def broken_query(req, res):
        res.state = [1, 2, 3]  # half-filled when it failed: none of it goes out
        res.grid_shape = [3, 1, 1]
        raise IndexError("index 7 is out of bounds for axis 0 with size 3")

    log = _Log()
    res = service_callback("query_occupancy", broken_query, log)(QueryOccupancy.Request(), QueryOccupancy.Response())
    assert res.success is False
    assert (
        res.message
        == "query_occupancy failed (internal error) IndexError: index 7 is out of bounds for axis 0 with size 3"
    )
    assert len(res.state) == len(res.label) == len(res.p_occ) == len(res.label_prob) == 0 and list(res.grid_shape) == [
        0,
        0,
        0,
    ]
    (logged,) = log.errors
    assert logged.startswith("query_occupancy: internal error") and "Traceback (most recent call last)" in logged
    assert "broken_query" in logged  # the traceback reaches the failing frame

    def broken_reset(req, res):
        raise MemoryError()

    res = service_callback("reset", broken_reset, log)(Trigger.Request(), Trigger.Response())
    assert res.success is False and res.message == "reset failed (internal error) MemoryError: "

    def fine(req, res):
        res.success, res.message = True, f"saved to {req.path}"
        return res

    res = service_callback("save_map", fine, log)(SaveMap.Request(path="m.gemocc"), SaveMap.Response())
    assert res.success and res.message == "saved to m.gemocc" and len(log.errors) == 2


def test_client_keeps_the_latest_outputs_only(rclpy_context):
    """A client left running keeps the newest ``keep`` clouds and graphs (received over DDS), and counts all."""
    import rclpy
    from sensor_msgs.msg import PointCloud2

    from gem_occ_interfaces.msg import SubmapGraph
    from gem_occ_ros.ros.client import GemOccClient
    from gem_occ_ros.ros.qos import map_output_qos

    client = GemOccClient(context=rclpy_context, keep=3)
    node = rclpy.create_node("fake_gem_occ", context=rclpy_context)
    try:
        clouds = node.create_publisher(PointCloud2, "gem_occ/occupied_voxels", map_output_qos())
        graphs = node.create_publisher(SubmapGraph, "gem_occ/submap_graph", map_output_qos())
        client.wait_for(lambda: clouds.get_subscription_count() and graphs.get_subscription_count(), 20, what="match")
        for i in range(10):  # one at a time: the latched outputs keep only the last sample (depth 1)
            clouds.publish(PointCloud2(width=i))
            graphs.publish(SubmapGraph(active_submap=i))
            n = i + 1
            client.wait_for(lambda n=n: client.cloud_count == client.graph_count == n, 20, what=f"output {n}")
        assert [c.width for c in client.clouds] == [7, 8, 9] and client.latest_cloud().width == 9
        graph, markers, count = client.latest_graph()
        assert graph.active_submap == 9 and markers is None and count == 10 and len(client.graphs) == 3
    finally:
        node.destroy_node()
        client.close()
