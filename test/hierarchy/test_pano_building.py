"""A pano-centric (6 sub-camera) building sequence maps end to end through the node's pipeline."""

from __future__ import annotations

import dataclasses

import numpy as np

from gem_occ_ros.labels import STATE_OCCUPIED
from gem_occ_ros.mapper import Mapper, load_map
from gem_occ_ros.types import ObservationGroup
from hierarchy.conftest import small_config


def test_pano_building_maps_end_to_end(tmp_path):
    from gem_occ_ros.bag.replay import Replayer
    from gem_occ_ros.data.sim import PANO_FACES, iter_frames, make_scene
    from gem_occ_ros.pipeline import MappingPipeline

    scene = make_scene("building", 0, floors=1)
    groups = [f.observation for f in iter_frames(scene, 0, frames=10, pano=True, pano_size=24)]
    assert all(isinstance(g, ObservationGroup) and len(g) == 6 for g in groups)
    cfg = dataclasses.replace(
        small_config(segment_period=3, deactivate_after=3), cameras=[f"cam_{f}" for f in PANO_FACES]
    )
    # The node's own pipeline (stamp synchronizer -> queue -> mapper), offline, with the hierarchical mapper.
    mapper = Mapper(cfg)
    pipeline = MappingPipeline(cfg, mapper=mapper, realtime=False)
    report = Replayer(cfg, pipeline=pipeline, progress=False).run_steps(groups)
    assert mapper.frames == len(groups), report
    submaps, edges, active = pipeline.submap_graph()
    assert len(submaps) >= 2 and edges and active in {s.id for s in submaps}
    # Submaps follow the simulator's rooms: each node's anchor (1 m up) lies in a room or the corridor.
    rooms = scene.room_at(np.array([s.anchor[:3, 3] + [0, 0, 1.0] for s in submaps]), margin=0.2)
    assert np.all(rooms > 0)
    # What the node publishes, built by its own message code.
    from gem_occ_ros.ros.graph import graph_markers, submap_graph_msg

    msg = submap_graph_msg(submaps, edges, active=active, frame_id="map", stamp=pipeline_stamp())
    assert len(msg.submaps) == len(submaps) and len(graph_markers(msg).markers) >= 1 + 2 * len(submaps)
    lo, hi = scene.bounds()
    _, r = mapper.query_box(lo, hi, 0.2)
    assert np.count_nonzero(r.state == STATE_OCCUPIED) > 100
    path = tmp_path / "pano.gemocc"
    mapper.save(path)
    back = load_map(path)
    assert back.submap_graph().to_dict() == mapper.submap_graph().to_dict()
    flat = load_map(path, flat=True)  # the same map seen flat
    assert flat.memory.kind == "flat" and flat.num_gaussians == mapper.num_gaussians


def pipeline_stamp():
    from builtin_interfaces.msg import Time

    return Time(sec=1, nanosec=0)
