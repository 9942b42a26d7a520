"""The fusion steps: the flat memory's overlapped steps (free cache carved in a second thread) against the
sequential ones, and a rejected observation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gem_occ_ros.bench.room import evidence_from_frame
from gem_occ_ros.core.config import CoreConfig
from gem_occ_ros.core.flat import FlatMemory
from gem_occ_ros.core.steps import IntegrateStats, apply_free_space, fuse_observation, lift_observation
from gem_occ_ros.errors import InputError


def _state(mem: FlatMemory) -> list[np.ndarray]:
    _, arrays = mem.state()
    return [arrays[k] for k in sorted(arrays)]


def test_flat_integrate_equals_the_sequential_steps(room_frames):
    # No maintenance: the sequential reference below runs the fusion steps only.
    cfg = CoreConfig(maintenance_period=0)
    overlapped, sequential = FlatMemory(cfg), FlatMemory(cfg)
    for f in room_frames[:8]:
        ev = evidence_from_frame(f)
        st = overlapped.integrate([ev])
        ref = IntegrateStats()
        obs = lift_observation([ev], cfg, ref)
        apply_free_space(sequential.store, sequential.free, obs, cfg, ref)
        fuse_observation(sequential.store, obs, cfg, ref)
        assert (st.matched, st.inserted, st.free_updated, st.free_rays) == (
            ref.matched, ref.inserted, ref.free_updated, ref.free_rays,
        )  # fmt: skip
    assert len(overlapped.free) > 0
    for a, b in zip(_state(overlapped), _state(sequential)):
        np.testing.assert_array_equal(a, b)


def test_rejected_observation_leaves_the_free_cache_alone(room_frames):
    mem = FlatMemory(CoreConfig())
    mem.integrate([evidence_from_frame(room_frames[0])])
    before = _state(mem)
    good = evidence_from_frame(room_frames[1])
    bad = dataclasses.replace(evidence_from_frame(room_frames[2]), confidence=np.ones((3, 3), np.float32))
    with pytest.raises(InputError, match="confidence"):
        mem.integrate([good, bad])
    for a, b in zip(_state(mem), before):
        np.testing.assert_array_equal(a, b)
