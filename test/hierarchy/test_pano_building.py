"""A pano-centric (6 sub-camera) building sequence maps end to end through the hierarchical Mapper."""

from __future__ import annotations

import numpy as np

from gem_occ_ros.core.mapper import load_map
from gem_occ_ros.hierarchy.mapper import HierarchicalMapper, load_hierarchical_map
from gem_occ_ros.labels import STATE_OCCUPIED
from gem_occ_ros.types import ObservationGroup
from hierarchy.conftest import small_config


def test_pano_building_maps_end_to_end(tmp_path):
    from gem_occ_ros.data.sim import iter_frames, make_scene

    scene = make_scene("building", 0, floors=1)
    frames = list(iter_frames(scene, 0, frames=10, pano=True, pano_size=24))
    m = HierarchicalMapper(small_config(segment_period=3, deactivate_after=3))
    for f in frames:
        assert isinstance(f.observation, ObservationGroup) and len(f.observation) == 6
        m.integrate(f.observation)
    g = m.submap_graph()
    assert len(g.nodes) >= 2 and g.edges
    # Submaps follow the simulator's rooms: each node's centre lies in a room or the corridor.
    rooms = scene.room_at(np.array([n.anchor[:3, 3] + [0, 0, 1.0] for n in g.nodes]), margin=0.2)
    assert np.all(rooms > 0)
    lo, hi = scene.bounds()
    _, r = m.query_box(lo, hi, 0.2)
    assert np.count_nonzero(r.state == STATE_OCCUPIED) > 100
    path = tmp_path / "pano.gemocc"
    m.save(path)
    back = load_hierarchical_map(path)
    assert back.submap_graph().to_dict() == g.to_dict()
    flat = load_map(path)  # the core reader sees the same map, flat
    assert flat.num_gaussians == m.num_gaussians
