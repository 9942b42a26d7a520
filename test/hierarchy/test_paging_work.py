"""Work the hierarchy saves per observation: paging hysteresis, and re-segmentations that re-check only the
inactive submaps where ownership changed (the map stays the one a full check makes)."""

from __future__ import annotations

import numpy as np

from gem_occ_ros.core.persistence import read_map_file, write_map_file
from gem_occ_ros.hierarchy import resegment
from gem_occ_ros.hierarchy.memory import HierarchicalMemory
from gem_occ_ros.hierarchy.paging import expired, note_visit
from gem_occ_ros.hierarchy.resegment import owner_changes
from gem_occ_ros.hierarchy.segmentation import Segmentation
from gem_occ_ros.hierarchy.submap import Submap
from hierarchy.conftest import run, small_config


def _memory_with_room(**hier) -> tuple[HierarchicalMemory, Submap]:
    mem = HierarchicalMemory(small_config(deactivate_after=4, **hier))
    s = mem.shared
    sm = Submap(1, np.zeros(3), np.ones(3), last_touch=0)
    s.submaps[1] = sm
    return mem, sm


def test_a_room_paged_back_soon_after_leaving_stays_longer_each_time():
    mem, sm = _memory_with_room(deactivate_after_max=16)
    s = mem.shared
    s.frames = 5
    assert expired(s) == [1]  # untouched for 5 > 4 observations
    waits = []
    for _ in range(4):
        sm.left_at = s.frames  # it left the cache ...
        s.frames += 2  # ... and is paged back in 2 observations later
        note_visit(s, sm)
        sm.last_touch = s.frames
        waits.append(sm.linger)
        s.frames += sm.linger
        assert expired(s) == []  # untouched for exactly its linger: still in the cache
        s.frames += 1
        assert expired(s) == [1]
    assert waits == [8, 16, 16, 16]  # doubled up to deactivate_after_max
    # Back after a long absence: it starts over.
    sm.left_at = s.frames
    s.frames += 17
    note_visit(s, sm)
    assert sm.linger == 4


def test_without_hysteresis_every_room_leaves_after_deactivate_after():
    mem, sm = _memory_with_room(deactivate_after_max=4)
    s = mem.shared
    sm.left_at, s.frames = 0, 1
    note_visit(s, sm)
    sm.last_touch = s.frames
    s.frames += 5
    assert expired(s) == [1]


def test_the_camera_s_room_never_expires():
    mem, _ = _memory_with_room()
    s = mem.shared
    s.frames, s.current = 100, 1
    assert expired(s) == []


def _seg(owner: np.ndarray, origin=(0, 0, 0)) -> Segmentation:
    return Segmentation(
        origin=np.asarray(origin, np.int64), voxel=0.2, owner=owner, open_labels=np.zeros((0, 0, 0), np.int16)
    )


def test_owner_changes_are_found_where_a_boundary_moved_and_nowhere_else():
    old = np.ones((10, 4, 3), np.int16)
    old[5:] = 2
    new = old.copy()
    new[4] = 2  # the boundary between the rooms moved by a voxel at x = 0.8 .. 1.0 m
    ids = np.array([0, 7, 9], np.int32)
    ch = owner_changes(_seg(old), ids, _seg(new), ids)
    assert ch is not None
    assert ch.meets(np.array([0.85, 0.1, 0.1]), np.array([0.9, 0.3, 0.3]))
    assert not ch.meets(np.array([1.5, 0.3, 0.1]), np.array([1.7, 0.5, 0.3]))  # deep in room 9
    # Labels renumbered, ownership the same: no change at all.
    ch = owner_changes(_seg(old), ids, _seg(3 - old), np.array([0, 9, 7], np.int32))
    assert ch is not None and not ch.diff.any()
    # A grown grid: what it adds counts as changed where it has an owner.
    grown = np.ones((12, 4, 3), np.int16)
    grown[6:] = 2
    ch = owner_changes(_seg(old), ids, _seg(grown, origin=(-2, 0, 0)), ids)
    assert ch is not None and ch.diff[:2].all()
    # A grid that no longer covers the old one, or another voxel: not comparable (everything is checked).
    assert owner_changes(_seg(old), ids, _seg(old[:5]), ids) is None
    assert owner_changes(None, ids, _seg(old), ids) is None


def _fingerprint(mem: HierarchicalMemory) -> list[np.ndarray]:
    s = mem.shared
    out = [v for _, v in sorted(s.cache.arrays().items())]
    for _, sm in sorted(s.submaps.items()):
        if sm.gaussians is not None:
            out += [v for _, v in sorted(sm.gaussians.arrays().items())]
    return [*out, s.region_keys, s.region_ids]


def test_re_checking_only_changed_submaps_gives_the_map_a_full_check_gives(loop_evidence, monkeypatch):
    evs, _ = loop_evidence
    cfg = small_config(deactivate_after=2, deactivate_after_max=2)
    fast = run(HierarchicalMemory(cfg), evs)
    monkeypatch.setattr(resegment, "owner_changes", lambda *a: None)
    full = run(HierarchicalMemory(cfg), evs)
    assert any(e[0] == "deactivate" for e in fast.events)
    assert [e for e in fast.events] == [e for e in full.events]
    a, b = _fingerprint(fast), _fingerprint(full)
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))


def test_paging_state_survives_save_and_load(mapped_loop, tmp_path):
    mem = mapped_loop[0]
    header, arrays = mem.state()
    path = tmp_path / "h.gemocc"
    write_map_file(path, {"hierarchy": header}, arrays)
    head, arr = read_map_file(path)
    back = HierarchicalMemory.from_state(mem.config, head["hierarchy"], arr)

    def paging(m: HierarchicalMemory) -> dict[int, tuple[int, int]]:
        return {i: (sm.linger, sm.left_at) for i, sm in m.shared.submaps.items()}

    assert paging(back) == paging(mem)
    assert any(left >= 0 for _, left in paging(mem).values())
    assert back.shared.recheck == mem.shared.recheck
