"""HierarchicalMemory: re-activation on revisit, bounded growth, queries, compaction, budget, persistence."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

from gem_occ_ros.core.persistence import read_map_file, write_map_file
from gem_occ_ros.core.spatial_hash import pack_keys
from gem_occ_ros.errors import InputError
from gem_occ_ros.hierarchy import integration, paging, queries, topology
from gem_occ_ros.hierarchy.memory import HierarchicalMemory
from gem_occ_ros.labels import STATE_OCCUPIED, STATE_UNKNOWN
from hierarchy.conftest import run, sample_points, small_config
from hierarchy.synthetic import inactive_floaters, wall_view


def _centre(room) -> np.ndarray:
    return 0.5 * (np.asarray(room.lo) + np.asarray(room.hi))


def test_rooms_become_submaps_joined_at_the_doorway(mapped_loop, room_scene):
    mem, _, _, _ = mapped_loop
    g = mem.submap_graph()
    assert len(g.nodes) == 2
    a, b = mem.owner(np.array([_centre(room_scene.rooms[0]), _centre(room_scene.rooms[1])]))
    assert a != b and a > 0 and b > 0
    (edge,) = g.edges
    assert {edge.from_id, edge.to_id} == {a, b}
    door = np.asarray(room_scene.doorways[0].center)
    assert np.linalg.norm(np.asarray(edge.doorway[:2]) - door[:2]) < 0.8
    assert edge.traversals >= 2
    assert all(n.floor_level == 0 and n.explored_area > 3.0 for n in g.nodes)


def test_reentering_a_room_reactivates_its_submap(mapped_loop, flat_loop, room_scene):
    mem, _, _, at_back = mapped_loop
    s = mem.shared
    rid = at_back["room_id"]
    assert rid > 0 and at_back["room_active"] is False, "the room should have left the cache in the hallway"
    assert s.submaps[rid].active
    assert ("deactivate", rid, ()) in mem.events
    assert set(s.submaps) == at_back["ids"], "re-entry must not create a new submap"
    assert s.current == rid
    # The room's surfaces were fused into its Gaussians, not duplicated: as many as one flat store holds.
    n_hier = int(np.sum(mem.owner(s.cache.mu) == rid))
    n_flat = int(np.sum(mem.owner(flat_loop.memory.store.mu) == rid))
    assert n_hier <= 1.05 * n_flat, (n_hier, n_flat)


def test_revisit_loop_does_not_grow_without_bound(mapped_loop):
    mem0, evs, _, _ = mapped_loop
    mem = copy.deepcopy(mem0)
    first = mem.num_gaussians
    run(mem, evs, t0=100.0)
    second = mem.num_gaussians
    assert second <= 1.1 * first, (first, second)
    assert set(mem.shared.submaps) == set(mem0.shared.submaps)


def test_queries_match_the_flat_memory(mapped_loop, flat_loop, room_scene):
    mem, _, _, _ = mapped_loop
    lo, hi = room_scene.bounds(margin=0.0)
    pts = sample_points(lo, hi, 20000)
    a, b = mem.query(pts), flat_loop.query(pts)
    occ_a, occ_b = a.state == STATE_OCCUPIED, b.state == STATE_OCCUPIED
    assert np.mean(a.state == b.state) > 0.97
    assert np.sum(occ_a & occ_b) / max(np.sum(occ_a | occ_b), 1) > 0.85
    # Dense box, streamed submap by submap, against the flat dense query (at the native sampling, where a
    # cell is its centre; coarser boxes reduce sub-cells, see core.query).
    shape, rb = mem.query_box(lo, hi, 0.05)
    shape_f, rf = flat_loop.query_box(lo, hi, 0.05)
    assert shape == shape_f
    ob, of = rb.state == STATE_OCCUPIED, rf.state == STATE_OCCUPIED
    assert np.sum(ob & of) / np.sum(ob | of) > 0.85
    assert np.mean(rb.state == rf.state) > 0.97
    # Points and dense box agree with each other: a box cell answers for its whole volume, so a cell whose
    # centre is OCCUPIED is OCCUPIED, or the surface it is near lies on its face and went to the face
    # neighbour on the solid side (docs/interfaces.md); a cell whose centre is firmly occupied is OCCUPIED.
    centres = lo + (np.argwhere(np.ones(shape, bool)) + 0.5) * 0.05
    at = mem.query(centres)
    at_centres = at.state
    occ = (rb.state == STATE_OCCUPIED).reshape(shape)
    beside = np.zeros_like(occ)
    for axis in range(3):
        for step in (1, -1):
            beside |= np.roll(occ, step, axis=axis)
    centre_occ = at_centres == STATE_OCCUPIED
    assert np.count_nonzero(centre_occ) > 10000
    assert np.mean((occ | beside).ravel()[centre_occ]) > 0.99
    assert np.all(rb.state[centre_occ & (at.p_occ > 0.9)] == STATE_OCCUPIED)
    assert np.mean(at_centres == rb.state) > 0.95


def test_query_input_and_streamed_box(mapped_loop, room_scene):
    mem, _, _, _ = mapped_loop
    lo, hi = room_scene.bounds(margin=0.0)
    with pytest.raises(InputError):
        mem.query(np.zeros((3, 2)))
    # Streaming: disjoint chunks; a box away from every submap is never evaluated (all UNKNOWN).
    chunks = list(queries.iter_box(mem.shared, lo, hi, 0.2))
    assert chunks and sum(int(np.prod(c[1])) for c in chunks) <= int(np.prod(mem.query_box(lo, hi, 0.2)[0]))
    far = np.asarray(hi) + 20.0
    assert not list(queries.iter_box(mem.shared, far, far + 2.0, 0.2))
    assert np.all(mem.query_box(far, far + 2.0, 0.2)[1].state == STATE_UNKNOWN)


def test_compaction_and_budget_offload_keep_answers(mapped_loop, tmp_path, room_scene):
    mem = copy.deepcopy(mapped_loop[0])
    s = mem.shared
    lo, hi = room_scene.bounds(margin=0.0)
    pts = sample_points(lo, hi, 5000, seed=2)
    before = mem.query(pts)
    # Every submap but the camera's leaves the cache, then goes to disk under a tiny budget.
    paging.deactivate(s, *[sid for sid in s.submaps if sid != s.current])
    compacted = mem.query(pts)
    assert np.mean(before.state == compacted.state) > 0.97
    # Dense boxes read the compact submaps in place; they agree with the dense box of the same map while every
    # submap was in the cache, for the whole building and inside one inactive submap's bounds.
    inactive = next(sm for sm in s.submaps.values() if not sm.active)
    shape, dense = mem.query_box(lo, hi, 0.05)
    _, cached = mapped_loop[0].query_box(lo, hi, 0.05)
    centres = lo + (np.argwhere(np.ones(shape, bool)) + 0.5) * 0.05
    assert np.mean(cached.state == dense.state) > 0.99
    inside = np.all((centres >= inactive.lo) & (centres <= inactive.hi), axis=1)
    assert np.mean(cached.state[inside] == dense.state[inside]) > 0.99
    assert 0 < np.sum(dense.state[inside] == STATE_OCCUPIED) < np.sum(dense.state == STATE_OCCUPIED)
    s.hcfg.memory_budget_mb = 1e-3
    s.hcfg.offload_dir = str(tmp_path)
    paging.enforce_budget(s)
    assert mem.stats()["hierarchy"]["offloaded_submaps"] >= 1
    assert list(tmp_path.glob("submap_*.npz"))
    paged = mem.query(pts)
    assert np.array_equal(paged.state, compacted.state)
    assert np.any(paged.state != STATE_UNKNOWN)
    assert np.array_equal(mem.query_box(lo, hi, 0.05)[1].state, dense.state)


def test_save_load_keeps_the_graph(mapped_loop, tmp_path, room_scene):
    mem, _, _, _ = mapped_loop
    header, arrays = mem.state()
    path = tmp_path / "h.gemocc"
    write_map_file(path, {"hierarchy": header}, arrays)
    head, arr = read_map_file(path)
    mem2 = HierarchicalMemory.from_state(mem.config, head["hierarchy"], arr)
    assert mem2.submap_graph().to_dict() == mem.submap_graph().to_dict()
    lo, hi = room_scene.bounds(margin=0.0)
    pts = sample_points(lo, hi, 3000, seed=3)
    assert np.array_equal(mem2.query(pts).state, mem.query(pts).state)
    assert np.array_equal(mem2.owner(pts), mem.owner(pts))


def test_budget_coarsen_policy_shrinks_the_oldest_submaps(mapped_loop, room_scene):
    mem = copy.deepcopy(mapped_loop[0])
    s = mem.shared
    paging.deactivate(s, *[sid for sid in s.submaps if sid != s.current])
    n0, b0 = mem.num_gaussians, mem.memory_bytes()
    s.hcfg.budget_policy = "coarsen"
    s.hcfg.memory_budget_mb = 1e-3
    paging.enforce_budget(s)
    assert any(e[0] == "coarsen" for e in mem.events)
    assert mem.num_gaussians < n0 and mem.memory_bytes() < b0
    lo, hi = room_scene.bounds(margin=0.0)
    pts = sample_points(lo, hi, 3000, seed=4)
    assert np.mean(mem.query(pts).state == mapped_loop[0].query(pts).state) > 0.95


def test_a_camera_jump_across_a_corridor_counts_on_the_submaps_it_crosses():
    from gem_occ_ros.config import MapperConfig
    from gem_occ_ros.core.freespace import FreeSpaceCache
    from gem_occ_ros.hierarchy.segmentation import Segmentation
    from gem_occ_ros.hierarchy.submap import Submap

    # Three submaps in a row along x (room 1 | corridor 2 | room 3), all observed free: a panorama jump from
    # room 1 to room 3 passes through the corridor, so it is two crossings (1-2, 2-3), not an edge 1-3.
    s = HierarchicalMemory(MapperConfig()).shared
    owner = np.zeros((60, 20, 20), np.int16)
    owner[:20], owner[20:40], owner[40:] = 1, 2, 3
    s.seg = Segmentation(origin=np.zeros(3, np.int64), voxel=0.1, owner=owner, open_labels=owner.copy())
    s.seg_ids = np.array([0, 1, 2, 3], np.int32)
    for sid, x0 in ((1, 0.0), (2, 2.0), (3, 4.0)):
        s.submaps[sid] = Submap(sid, np.array([x0, 0.0, 0.0]), np.array([x0 + 2.0, 2.0, 2.0]))
    ijk = np.argwhere(np.ones((60, 20, 20), bool))
    keys = pack_keys(ijk)
    s.free = FreeSpaceCache.from_arrays(
        {"keys": keys, "counts": np.full(len(keys), 5), "masks": np.full(len(keys), -1)}, voxel=0.1
    )
    topology.traversal(s, 1, 3, np.array([1.0, 1.0, 1.0]), np.array([5.0, 1.0, 1.0]))
    assert set(s.edges) == {(1, 2), (2, 3)}
    assert all(e.traversals == 1 for e in s.edges.values())
    assert abs(s.edges[(1, 2)].doorway[0] - 2.0) <= 0.1 and abs(s.edges[(2, 3)].doorway[0] - 4.0) <= 0.1
    # Re-segmentation keeps a crossing edge only where the crossing lies on the two submaps' boundary: one
    # recorded under an earlier segmentation, deep inside room 3, goes.
    from gem_occ_ros.hierarchy.graph import GraphEdge

    s.edges[(1, 3)] = GraphEdge(1, 3, (5.0, 1.0, 1.0), traversals=1)
    topology.update_edges(s, s.seg, s.seg_ids)
    assert set(s.edges) == {(1, 2), (2, 3)}
    # A jump through unobserved space creates no edge.
    s.free = FreeSpaceCache(0.1)
    s.edges.clear()
    topology.traversal(s, 1, 3, np.array([1.0, 1.0, 1.0]), np.array([5.0, 1.0, 1.0]))
    assert not s.edges


def test_a_room_left_and_reentered_without_new_evidence_is_not_merged_again(mapped_loop):
    mem = copy.deepcopy(mapped_loop[0])
    s = mem.shared
    sid = next(i for i in s.submaps if i != s.current)
    paging.deactivate(s, sid)
    # One cycle folds in what was handed to the inactive room since its last compaction (appended unmerged).
    paging.activate(s, sid)
    paging.deactivate(s, sid)
    total = mem.num_gaussians
    for _ in range(3):
        paging.activate(s, sid)
        paging.deactivate(s, sid)
    assert mem.num_gaussians == total
    # Only Gaussians updated after the last compaction are visited by the next one.
    assert s.submaps[sid].compacted_stamp >= max(s.submaps[sid].gaussians.to_arrays()["stamp"])


def test_saved_hierarchy_header_is_strict_json(mapped_loop, tmp_path):
    import json

    from gem_occ_ros.mapper import Mapper, load_map

    mem = mapped_loop[0]
    path = tmp_path / "m.gemocc"
    Mapper(mem.config, memory=mem).save(path)
    head, _ = read_map_file(path)
    json.dumps(head, allow_nan=False)  # raises on NaN / Infinity, which other JSON readers reject
    back = load_map(path).memory
    assert isinstance(back, HierarchicalMemory)
    assert {s: b.compacted_stamp for s, b in back.shared.submaps.items()} == {
        s: b.compacted_stamp for s, b in mem.shared.submaps.items()
    }


def test_a_glimpse_carves_floaters_of_an_inactive_submap_in_place():
    from gem_occ_ros.config import MapperConfig
    from gem_occ_ros.core.steps import IntegrateStats, lift_observation

    # Camera at the origin looking along +z at a wall 3 m away; the inactive submap holds a floater at 1.5 m
    # (in front of the wall: seen through, carved), one at 3.5 m (behind it: unseen, kept) and one far off
    # to the side (outside the frame: not even decoded).
    s = HierarchicalMemory(MapperConfig()).shared
    sm = inactive_floaters(s, 7, [[0.0, 0.0, 1.5], [0.0, 0.0, 3.5], [30.0, 0.0, 1.5]])
    ev = wall_view()
    obs = lift_observation([ev], s.cfg, IntegrateStats())
    assert integration.carve_inactive(s, {7}, obs) == 1
    after = dict(zip(map(tuple, sm.gaussians.to_arrays()["mu"].round(2)), sm.gaussians.to_arrays()["logodds"]))
    assert after[(0.0, 0.0, 1.5)] < 2.0 - 1e-3
    assert after[(0.0, 0.0, 3.5)] == pytest.approx(2.0, abs=1e-3)
    assert after[(30.0, 0.0, 1.5)] == pytest.approx(2.0, abs=1e-3)


def test_a_glimpse_is_fused_into_the_inactive_submap_in_place():
    from gem_occ_ros.config import MapperConfig
    from gem_occ_ros.core.fusion import fuse_evidence
    from gem_occ_ros.core.steps import IntegrateStats, lift_observation
    from gem_occ_ros.core.store import GaussianStore
    from gem_occ_ros.hierarchy.compact import CompactGaussians
    from gem_occ_ros.hierarchy.submap import Submap

    # An inactive room holds a wall 3 m in front of the camera, as first mapped. A glimpse of it again (the
    # submap not paged in) must strengthen those Gaussians, not add a second layer, and must not touch the
    # cache; a glimpse of more wall beside it adds Gaussians to the room.
    s = HierarchicalMemory(MapperConfig()).shared

    def wall_seen_from(x: float):
        return lift_observation([wall_view(x=x)], s.cfg, IntegrateStats())

    first = wall_seen_from(0.0)
    room = GaussianStore(s.cfg.hash_cell)
    fuse_evidence(room, first.batch, s.cfg)
    sm = Submap(7, room.mu.min(axis=0) - 0.1, room.mu.max(axis=0) + 0.1)
    sm.gaussians = CompactGaussians.from_store(room, anchor=room.mu.mean(axis=0), float16=True)
    s.submaps[7] = sm
    n0 = sm.gaussians.n
    seen0 = sm.gaussians.to_arrays()["count"].sum()

    again = wall_seen_from(0.0)
    integration.fuse_inactive(s, [7], np.full(len(again.batch), 7), again)
    a = sm.gaussians.to_arrays()
    assert s.cache.n == 0
    assert sm.gaussians.n <= 1.05 * n0, "the glimpse matched the room's Gaussians instead of adding a layer"
    assert a["count"].sum() > seen0 + 0.9 * len(again.batch)
    assert np.all(np.diff(a["mu"][:, 0]) >= 0)  # still sorted by x for the dense queries

    beside = wall_seen_from(1.5)
    integration.fuse_inactive(s, [7], np.full(len(beside.batch), 7), beside)
    grown = sm.gaussians.to_arrays()["mu"]
    assert sm.gaussians.n > 1.2 * n0 and grown[:, 0].max() > room.mu[:, 0].max() + 1.0
    assert sm.num_gaussians == sm.gaussians.n and sm.hi[0] >= grown[:, 0].max()


def test_revisiting_mapped_space_skips_the_resegmentation_exploring_does_not(loop_evidence):
    # Segmentation costs the most of an observation's hierarchy work; seeing mapped space again adds no free
    # voxels and must not pay it, while new space must still be segmented on the next period.
    evs, back = loop_evidence
    stay = [dataclasses.replace(evs[back - 1], stamp=evs[back - 1].stamp + 0.1 * (i + 1)) for i in range(12)]
    # The first period of standing still may still segment what the last frames before it added.
    mem = run(HierarchicalMemory(small_config(segment_min_growth=0.01)), evs[:back] + stay[:5])
    seg = mem.shared.seg
    run(mem, stay[5:])
    assert mem.shared.seg is seg, "standing still re-segmented the map"
    run(mem, evs[back:])
    assert mem.shared.seg is not seg, "new space was never segmented"
    every = run(HierarchicalMemory(small_config()), evs[:back] + stay[:5])
    seg = every.shared.seg
    run(every, stay[5:])
    assert every.shared.seg is not seg, "segment_min_growth 0 (the default) must re-segment every period"
