"""``Mapper.query_box(..., exact=True)``: the exact answer of a hierarchical map at a level-of-detail
resolution, as with the summaries switched off; the flat memory answers the same either way."""

from __future__ import annotations

import copy

import numpy as np

from gem_occ_ros.config import MapperConfig
from gem_occ_ros.mapper import Mapper

FIELDS = ("state", "label", "p_occ", "label_prob")


def _same(a, b) -> bool:
    return a[0] == b[0] and all(np.array_equal(getattr(a[1], f), getattr(b[1], f)) for f in FIELDS)


def test_exact_box_bypasses_the_summaries_through_the_mapper(mapped_loop, room_scene):
    mem = copy.deepcopy(mapped_loop[0])
    assert any(not sm.active for sm in mem.shared.submaps.values())  # inactive submaps answer from summaries
    m = Mapper(MapperConfig(), memory=mem)
    lo, hi = room_scene.bounds(margin=0.1)
    res = mem.shared.hcfg.lod_voxel
    summary, exact = m.query_box(lo, hi, res), m.query_box(lo, hi, res, exact=True)
    mem.shared.hcfg.lod_queries = False
    off = m.query_box(lo, hi, res)
    assert _same(exact, off)
    assert not _same(summary, exact)  # the summaries' answer is a different (pooled) one


def test_the_flat_memory_answers_the_same_exact_or_not(mapped_loop):
    cfg = MapperConfig()
    cfg.hierarchy.enabled = False
    m = Mapper(cfg)
    for ev in mapped_loop[1][:6]:
        m.integrate_evidence(ev)
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([3.0, 3.0, 2.0])
    assert _same(m.query_box(lo, hi, 0.2), m.query_box(lo, hi, 0.2, exact=True))
