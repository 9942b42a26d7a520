"""Fixtures of the hierarchy tests: a room + hallway scene, rendered at low resolution, and a mapped loop."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gem_occ_ros.config import MapperConfig
from hierarchy.synthetic import render_evidence, room_hall_loop

SIZE = (48, 36)


def small_config(**hier) -> MapperConfig:
    """Defaults with a short cache window so a small loop leaves and re-enters rooms."""
    cfg = MapperConfig()
    opts = {"segment_period": 3, "deactivate_after": 4}
    opts.update(hier)
    return dataclasses.replace(cfg, hierarchy=dataclasses.replace(cfg.hierarchy, **opts))


@pytest.fixture(scope="session")
def room_scene():
    from gem_occ_ros.data.layout import make_room_scene

    return make_room_scene(0)


@pytest.fixture(scope="session")
def loop_evidence(room_scene):
    """(evidence of one room -> hallway -> room loop, index where the return starts)."""
    from gem_occ_ros.data.render import Renderer, scannet_intrinsics

    renderer = Renderer(room_scene, shadows=False)
    K = scannet_intrinsics(*SIZE)
    poses, back = room_hall_loop(room_scene)
    return [render_evidence(renderer, K, T, SIZE, 0.1 * i) for i, T in enumerate(poses)], back


def run(mem, evidences, *, t0: float = 0.0):
    """Integrate each evidence as one observation (stamps shifted by ``t0``)."""
    for ev in evidences:
        ev = dataclasses.replace(ev, stamp=ev.stamp + t0)
        mem.integrate([ev])
    return mem


@pytest.fixture(scope="session")
def mapped_loop(loop_evidence):
    """(HierarchicalMemory after one loop, evidence, return index, state at the return).

    The state at the return (before re-entering the room) is a dict: ``room_id``, ``room_active``, ``ids``.
    """
    from gem_occ_ros.hierarchy.memory import HierarchicalMemory

    evs, back = loop_evidence
    mem = run(HierarchicalMemory(small_config()), evs[:back])
    room = mem.owner(np.asarray([[1.0, 1.0, 1.0]]))  # a point well inside the room
    rid = int(room[0])
    submaps = mem.shared.submaps
    at_back = {"room_id": rid, "room_active": submaps[rid].active if rid in submaps else None}
    at_back["ids"] = set(submaps)
    run(mem, evs[back:])
    return mem, evs, back, at_back


@pytest.fixture(scope="session")
def flat_loop(loop_evidence):
    """The flat Mapper after the same loop."""
    from gem_occ_ros.mapper import Mapper

    flat = Mapper(small_config(enabled=False), predictor=object())
    for ev in loop_evidence[0]:
        flat.integrate_evidence([ev])
    return flat


def sample_points(lo, hi, n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, 3))
