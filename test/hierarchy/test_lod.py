"""Level-of-detail summaries of inactive submaps: their answer, where they change, the map file, offload."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

from gem_occ_ros.config import MapperConfig
from gem_occ_ros.core.persistence import read_map_file, write_map_file
from gem_occ_ros.hierarchy import integration, lod, paging, resegment
from gem_occ_ros.hierarchy.memory import HierarchicalMemory
from gem_occ_ros.labels import STATE_OCCUPIED
from hierarchy.conftest import small_config
from hierarchy.synthetic import inactive_floaters, wall_view

FIELDS = ("state", "label", "p_occ", "label_prob")
SUMMARY = ("occ", "free", "p_occ", "label", "label_prob")


@pytest.fixture
def all_inactive(mapped_loop):
    """A copy of the mapped loop with every submap out of the cache (summaries current)."""
    mem = copy.deepcopy(mapped_loop[0])
    paging.deactivate(mem.shared, *mem.shared.active_ids)
    lod.refresh(mem.shared)
    return mem


def _same_summary(a, b) -> bool:
    """The same answer: equal voxels on the union of the two grids (a grid's outside is UNKNOWN, all zero)."""
    if (a.voxel, a.sub) != (b.voxel, b.sub):
        return False
    lo = np.minimum(a.origin, b.origin)
    hi = np.maximum(a.origin + np.asarray(a.shape), b.origin + np.asarray(b.shape))

    def embed(g, k):
        out = np.zeros(tuple(hi - lo), getattr(g, k).dtype)
        o = g.origin - lo
        out[o[0] : o[0] + g.shape[0], o[1] : o[1] + g.shape[1], o[2] : o[2] + g.shape[2]] = getattr(g, k).reshape(
            g.shape
        )
        return out

    return all(np.array_equal(embed(a, k), embed(b, k)) for k in SUMMARY)


def _current(mem: HierarchicalMemory) -> bool:
    """Every inactive submap's summary equals one built from scratch from what it holds now."""
    s = mem.shared
    lod.refresh(s)
    inactive = [sm for sm in s.submaps.values() if not sm.active]
    return bool(inactive) and all(sm.lod is not None and _same_summary(sm.lod, lod.build(s, sm)) for sm in inactive)


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.count_nonzero(a & b)) / max(int(np.count_nonzero(a | b)), 1)


def test_the_summary_answer_agrees_with_the_fine_answer_max_pooled(all_inactive, room_scene):
    mem = all_inactive
    # On the 0.05 m lattice of the summaries' samples (the room's bounds are), off their 0.2 m grid: a
    # cell pools the samples of two summary voxels per axis.
    lo, _ = room_scene.bounds(margin=0.1)
    lo = lo + np.array([0.05, -0.1, 0.15])
    for res, k in ((0.2, 4), (0.3, 6)):
        shape = (np.array([8.0, 5.0, 3.0]) / res).astype(int)
        hi = lo + shape * res
        got, r = mem.query_box(lo, hi, res)
        fshape, fine = mem.query_box(lo, hi, 0.05, exact=True)
        assert tuple(got) == tuple(shape) and tuple(fshape) == tuple(shape * k)
        pooled = (fine.state == STATE_OCCUPIED).reshape(fshape)
        pooled = pooled.reshape(shape[0], k, shape[1], k, shape[2], k).any(axis=(1, 3, 5)).ravel()
        occ = r.state == STATE_OCCUPIED
        assert np.count_nonzero(pooled) > 200
        assert _iou(occ, pooled) >= 0.9, res
        # An occupied cell's P_occ exceeds tau_occ, every other's does not, as in the exact answer.
        assert np.all(r.p_occ[occ] > mem.shared.cfg.tau_occ) and np.all(r.p_occ[~occ] <= mem.shared.cfg.tau_occ)
        assert np.all(r.label[~occ] == 0)


def test_finer_or_exact_queries_answer_as_without_summaries(all_inactive, room_scene):
    mem = all_inactive
    off = dataclasses.replace(small_config(), hierarchy=dataclasses.replace(small_config().hierarchy, lod_voxel=0.0))
    plain = HierarchicalMemory.from_state(off, *mem.state())
    assert all(sm.lod is None for sm in plain.shared.submaps.values())
    assert all(sm.lod is not None for sm in mem.shared.submaps.values())
    lo, hi = room_scene.bounds(margin=0.1)
    lo = lo + 0.013
    for res, exact in ((0.1, False), (0.15, False), (0.2, True), (0.3, True)):
        a = mem.query_box(lo, hi, res, exact=exact)
        b = plain.query_box(lo, hi, res)
        assert a[0] == b[0]
        for f in FIELDS:
            assert np.array_equal(getattr(a[1], f), getattr(b[1], f)), (res, f)
    # lod_queries: false answers every box exactly too.
    mem.shared.hcfg = dataclasses.replace(mem.shared.hcfg, lod_queries=False)
    a, b = mem.query_box(lo, hi, 0.2), plain.query_box(lo, hi, 0.2)
    assert all(np.array_equal(getattr(a[1], f), getattr(b[1], f)) for f in FIELDS)


def test_summaries_are_current_after_a_loop_of_leaving_and_reentering_rooms(mapped_loop):
    # The loop leaves the room, glimpses it from the hallway and re-enters it: every inactive submap's
    # summary is what it holds at the end, whether rebuilt whole or where a glimpse changed it.
    mem = mapped_loop[0]
    assert _current(mem)
    assert mem.hierarchy_stats()["lod_bytes"] > 0


def test_summaries_refreshed_every_observation_are_current_after_each(loop_evidence):
    evs, _ = loop_evidence
    mem = HierarchicalMemory(small_config(lod_refresh="observation"))
    for ev in evs:
        mem.integrate([ev])
        assert all(sm.lod is not None and sm.lod_token == 0 for sm in mem.shared.submaps.values() if not sm.active)
    assert mem.shared.lod_ms > 0 and _current(mem)


def test_a_summary_a_read_view_computes_is_kept_by_the_map(all_inactive, room_scene):
    from gem_occ_ros.mapper import Mapper

    mem = all_inactive
    s = mem.shared
    sid = next(iter(s.submaps))
    lod.mark(s.submaps[sid])  # stale: the next level-of-detail query recomputes it
    mapper = Mapper(mem.config, predictor=object(), memory=mem)
    view = mapper.read_view()
    lo, hi = room_scene.bounds(margin=0.1)
    _, r_view = view.query_box(lo, hi, 0.2)
    assert s.submaps[sid].lod_token != 0
    lod.refresh(s, compute=False)  # what the map does at the end of an observation
    assert s.submaps[sid].lod_token == 0
    assert s.submaps[sid].lod is view.memory.shared.submaps[sid].lod
    _, r = mapper.query_box(lo, hi, 0.2)
    assert all(np.array_equal(getattr(r, f), getattr(r_view, f)) for f in FIELDS)


def test_a_glimpse_that_carves_an_inactive_submap_changes_its_summary():
    from gem_occ_ros.core.steps import IntegrateStats, lift_observation

    # A floater 1.5 m in front of a camera that sees a wall at 3 m (carved), one behind the wall (kept).
    s = HierarchicalMemory(MapperConfig()).shared
    sm = inactive_floaters(s, 7, [[0.0, 0.0, 1.5], [0.0, 0.0, 3.5]])
    lod.refresh(s)
    before = copy.deepcopy(sm.lod)
    ev = wall_view()
    assert integration.carve_inactive(s, {7}, lift_observation([ev], s.cfg, IntegrateStats())) == 1
    assert sm.lod_dirty is not None  # only the carved box is recomputed
    lod.refresh(s)
    assert sm.lod_dirty is None and _same_summary(sm.lod, lod.build(s, sm))
    v = sm.lod.voxel
    at = tuple(int(i) for i in np.floor(np.array([0.0, 0.0, 1.5]) / v).astype(int) - sm.lod.origin)
    behind = tuple(int(i) for i in np.floor(np.array([0.0, 0.0, 3.5]) / v).astype(int) - sm.lod.origin)
    p_before, p_after = before.p_occ.reshape(before.shape), sm.lod.p_occ.reshape(sm.lod.shape)
    assert p_after[at] < p_before[at] - 1e-3
    assert p_after[behind] == p_before[behind]


def test_revisit_and_deactivation_reencode_the_summary(all_inactive):
    mem = all_inactive
    s = mem.shared
    sid = max(s.submaps, key=lambda i: s.submaps[i].num_gaussians)
    before = copy.deepcopy(s.submaps[sid].lod)
    paging.activate(s, sid)
    assert s.submaps[sid].lod is None  # in the cache: answered exactly
    # While in the cache the room loses its most certain Gaussians (a revisit that changes it).
    own = s.owner(s.cache.mu)
    drop = (own == sid) & (s.cache.logodds > np.quantile(s.cache.logodds[own == sid], 0.7))
    s.cache.remove(drop)
    paging.deactivate(s, sid)
    lod.refresh(s)
    assert not _same_summary(s.submaps[sid].lod, before)
    assert _current(mem)


def test_reassigned_gaussians_change_both_summaries(all_inactive):
    mem = all_inactive
    s = mem.shared
    a, b = sorted(s.submaps, key=lambda i: -s.submaps[i].num_gaussians)[:2]
    before = {i: copy.deepcopy(s.submaps[i].lod) for i in (a, b)}
    g = s.submaps[a].gaussians
    own = np.full(g.n, a, np.int32)
    moved = np.zeros(g.n, bool)
    moved[: g.n // 3] = True  # the third of a's Gaussians with the smallest x
    own[moved] = b
    resegment.move_out(s, a, own, moved)
    lod.refresh(s)
    assert all(not _same_summary(s.submaps[i].lod, before[i]) for i in (a, b))
    assert _current(mem)


def test_summaries_round_trip_through_the_map_file_and_are_rebuilt_when_absent(all_inactive, tmp_path):
    mem = all_inactive
    header, arrays = mem.state()
    assert any(k.startswith("hier_l") for k in arrays)
    path = tmp_path / "h.gemocc"
    write_map_file(path, {"hierarchy": header}, arrays)
    head, arr = read_map_file(path)
    back = HierarchicalMemory.from_state(mem.config, head["hierarchy"], arr)
    for sid, sm in mem.shared.submaps.items():
        assert _same_summary(back.shared.submaps[sid].lod, sm.lod)
    # A map written without summaries (an older file) gets them on load.
    old_head = copy.deepcopy(head["hierarchy"])
    for d in old_head["submaps"]:
        d.pop("lod", None)
    old = HierarchicalMemory.from_state(
        mem.config, old_head, {k: v for k, v in arr.items() if not k.startswith("hier_l")}
    )
    for sid, sm in mem.shared.submaps.items():
        assert _same_summary(old.shared.submaps[sid].lod, sm.lod)


def test_offloaded_submaps_keep_their_summaries(all_inactive, tmp_path, room_scene):
    mem = all_inactive
    s = mem.shared
    lo, hi = room_scene.bounds(margin=0.1)
    _, before = mem.query_box(lo, hi, 0.2)
    lod_bytes = mem.hierarchy_stats()["lod_bytes"]
    assert lod_bytes == sum(sm.lod.memory_bytes() for sm in s.submaps.values())
    s.hcfg = dataclasses.replace(s.hcfg, memory_budget_mb=1e-3, offload_dir=str(tmp_path))
    paging.enforce_budget(s)
    assert mem.hierarchy_stats()["offloaded_submaps"] == len(s.submaps)
    assert mem.hierarchy_stats()["lod_bytes"] == lod_bytes
    assert mem.memory_bytes() >= lod_bytes  # counted in the resident memory
    _, after = mem.query_box(lo, hi, 0.2)
    assert all(np.array_equal(getattr(after, f), getattr(before, f)) for f in FIELDS)


def test_a_changed_lod_voxel_rebuilds_the_summaries(all_inactive, room_scene):
    mem = all_inactive
    s = mem.shared
    s.hcfg = dataclasses.replace(s.hcfg, lod_voxel=0.4)
    lo, hi = room_scene.bounds(margin=0.1)
    _, r = mem.query_box(lo, hi, 0.4)
    assert all(sm.lod.voxel == 0.4 for sm in s.submaps.values())
    _, exact = mem.query_box(lo, hi, 0.4, exact=True)
    occ, occ_exact = r.state == STATE_OCCUPIED, exact.state == STATE_OCCUPIED
    assert np.count_nonzero(occ_exact) > 100 and _iou(occ, occ_exact) > 0.8
