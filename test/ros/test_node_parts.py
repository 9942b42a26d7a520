"""Pieces of the node without DDS: map_dir confinement, graph messages, parameter descriptors."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from gem_occ_ros.config import MapperConfig
from gem_occ_ros.errors import InputError
from gem_occ_ros.ros.graph import graph_markers, submap_graph_msg
from gem_occ_ros.ros.params import descriptor_for
from gem_occ_ros.ros.services import resolve_map_path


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
    node = SimpleNamespace(id=2, bounds_min=(0, 0, 0), bounds_max=(4, 3, 2.5), num_gaussians=7, anchor=np.eye(4),
                           last_update_ns=1_500_000_000, active=True)  # fmt: skip
    other = SimpleNamespace(id=5, bounds_min=(4, 0, 0), bounds_max=(8, 3, 2.5), num_gaussians=1, anchor=np.eye(4))
    edge = SimpleNamespace(from_id=2, to_id=5, doorway=(4, 1.5, 1), traversals=3)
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
    assert "topic, tf" in descriptor_for(specs["pose_source"]).additional_constraints
    assert descriptor_for(specs["cameras"]).type == 9  # STRING_ARRAY
