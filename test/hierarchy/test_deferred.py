"""Work the hierarchy does off the integrating thread or on a later observation (``hierarchy.deferred``): the
re-segmentation read on a period observation and applied ``segment_lag`` observations later, a leaving
submap compacted on a worker. The map is the one computing the same work on the spot gives."""

from __future__ import annotations

import numpy as np

from gem_occ_ros.core.persistence import read_map_file, write_map_file
from gem_occ_ros.hierarchy.memory import HierarchicalMemory
from gem_occ_ros.kernel_threads import set_kernel_threads
from hierarchy.conftest import run, sample_points, small_config


def _fingerprint(mem: HierarchicalMemory) -> list[np.ndarray]:
    s = mem.shared
    out = [v for _, v in sorted(s.cache.arrays().items())]
    out += [np.sort(s.free.arrays()["keys"])]
    for _, sm in sorted(s.submaps.items()):
        if sm.gaussians is not None:
            out += [v for _, v in sorted(sm.gaussians.arrays().items())]
        if sm.free is not None:
            out += [sm.free.keys, sm.free.counts]
    return [*out, s.region_keys, s.region_ids]


def _same(a: HierarchicalMemory, b: HierarchicalMemory) -> bool:
    x, y = _fingerprint(a), _fingerprint(b)
    return len(x) == len(y) and all(np.array_equal(u, v) for u, v in zip(x, y))


def _config(**hier):
    opts = {"segment_period": 4, "segment_lag": 2, "deactivate_after": 2, "deactivate_after_max": 2}
    return small_config(**{**opts, **hier})


def test_work_on_worker_threads_gives_the_map_computed_on_the_spot(loop_evidence):
    evs, _ = loop_evidence
    threaded = run(HierarchicalMemory(_config()), evs)
    inline = run(HierarchicalMemory(_config(worker_thread=False)), evs)
    assert sum(e[0] == "deactivate" for e in threaded.events) >= 2
    assert threaded.events == inline.events
    assert _same(threaded, inline)
    assert {k: (e.traversals, e.doorway) for k, e in threaded.shared.edges.items()} == {
        k: (e.traversals, e.doorway) for k, e in inline.shared.edges.items()
    }


def test_repeated_runs_and_kernel_thread_counts_give_one_map(loop_evidence):
    evs, _ = loop_evidence
    maps = []
    try:
        for threads in (1, 2, 2):
            set_kernel_threads(threads)
            maps.append(run(HierarchicalMemory(_config()), evs))
    finally:
        set_kernel_threads(10_000)
    assert all(_same(maps[0], m) and maps[0].events == m.events for m in maps[1:])


def test_a_segmentation_is_applied_segment_lag_observations_after_it_is_read(loop_evidence):
    evs, _ = loop_evidence
    for lag in (0, 2, 3):
        mem = HierarchicalMemory(_config(segment_lag=lag))
        applied = []
        for ev in evs:
            before = mem.shared.seg
            mem.integrate([ev])
            if mem.shared.seg is not before:
                applied.append(mem.shared.frames)
        later = [f for f in applied if f > 1]
        assert len(later) >= 3
        # Observations since the period one (4) it was read on: lag, or later if paging was under way
        # then, at the latest on the next period one (4).
        since = [f % 4 or 4 for f in later]
        assert all(d == 4 for d in since) if lag == 0 else all(lag <= d <= 4 for d in since)
        if lag:
            assert lag in since


def test_a_pending_segmentation_equals_segmenting_the_map_it_was_read_from(loop_evidence):
    from gem_occ_ros.hierarchy.resegment import segment

    evs, _ = loop_evidence
    mem = HierarchicalMemory(_config())
    checked = 0
    for ev in evs:
        mem.integrate([ev])
        s = mem.shared
        if s.pending is not None and s.frames % 4 == 0:
            now = segment(mem.read_copy().shared)
            later = s.pending.result()
            assert now is not None and later is not None
            assert np.array_equal(now.owner, later.owner) and np.array_equal(now.open_labels, later.open_labels)
            assert [(o.labels, o.voxels) for o in now.openings] == [(o.labels, o.voxels) for o in later.openings]
            checked += 1
    assert checked >= 3


def test_the_schedule_survives_save_and_load(loop_evidence, tmp_path):
    evs, back = loop_evidence
    cfg = _config()
    live = run(HierarchicalMemory(cfg), evs[:back])
    # Saved on an observation without a pending segmentation (that one is not in the map file).
    i = back
    while live.shared.pending is not None:
        live.integrate([evs[i]])
        i += 1
    header, arrays = live.state()
    path = tmp_path / "h.gemocc"
    write_map_file(path, {"hierarchy": header}, arrays)
    head, arr = read_map_file(path)
    loaded = HierarchicalMemory.from_state(cfg, head["hierarchy"], arr)
    s, t = live.shared, loaded.shared
    assert (t.leave_next, t.reassign_due, t.maintain_due, t.unfiled) == (
        s.leave_next, s.reassign_due, s.maintain_due, s.unfiled,
    )  # fmt: skip
    n0 = len(live.events)
    run(live, evs[i:])
    run(loaded, evs[i:])
    assert live.events[n0:] == loaded.events
    assert any(e[0] == "deactivate" for e in loaded.events)
    pts = sample_points(*live.bounds(), 3000)
    a, b = live.query(pts), loaded.query(pts)
    assert np.array_equal(a.state, b.state) and np.array_equal(a.label, b.label)


def test_submaps_leave_the_cache_however_often_other_steps_wait(loop_evidence):
    evs, _ = loop_evidence
    # Re-segmenting every 2 observations leaves a step waiting on nearly every one.
    mem = run(HierarchicalMemory(_config(segment_period=2, segment_lag=1)), evs)
    assert any(e[0] == "deactivate" for e in mem.events)
