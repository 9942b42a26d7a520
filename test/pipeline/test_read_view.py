"""Reads during the frame in flight: they answer the map after the last complete frame, at once.

The node's readers (service queries, the published outputs) go through ``MapAccess.reading``. While a frame
integrates, a reader with a current read view answers from it without waiting; with ``node.read_view_hold: 0``
there are no views and a reader waits for the frame and then answers the new map.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator, Sequence

import numpy as np
import pytest

from gem_occ_ros.config import MapperConfig
from gem_occ_ros.core.steps import IntegrateStats
from gem_occ_ros.data.box_room import BoxRoom
from gem_occ_ros.hierarchy.memory import HierarchicalMemory
from gem_occ_ros.mapper import Mapper
from gem_occ_ros.pipeline.map_access import MapAccess
from gem_occ_ros.tf_buffer import TransformBuffer
from gem_occ_ros.types import LocalEvidence, QueryResult

ROOM = BoxRoom(width=64, height=48)
FRAMES = 12
POINTS = np.random.default_rng(3).uniform((0.2, 0.2, 0.2), (4.8, 3.8, 2.4), (3000, 3))

# Module-level, not attributes of the memory: the read view deep-copies the memory, and a lock cannot be copied.
_ENTERED = threading.Event()
_RELEASE = threading.Event()


class _HeldMemory(HierarchicalMemory):
    """The hierarchical memory, whose integrate waits for the test's go-ahead once it has the map's lock."""

    def integrate(self, evidences: Sequence[LocalEvidence]) -> IntegrateStats:
        _ENTERED.set()
        assert _RELEASE.wait(30.0), "the test never released the integrate"
        return super().integrate(evidences)


@pytest.fixture
def released() -> Iterator[None]:
    _RELEASE.set()
    yield
    _RELEASE.set()  # a failing test must not leave an integrate thread blocked


def _access(hold: float) -> MapAccess:
    cfg = MapperConfig()
    cfg.node.read_view_hold = hold
    mapper = Mapper(cfg, memory=_HeldMemory(cfg))
    return MapAccess(cfg, mapper=mapper, tf=TransformBuffer(), tf_lock=threading.RLock())


def _same(a: QueryResult, b: QueryResult) -> bool:
    return all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ("state", "label", "p_occ", "label_prob"))


def _map_after(frames: int) -> QueryResult:
    """The answer at POINTS of a plain map of the first ``frames`` frames."""
    plain = Mapper(MapperConfig())
    for i in range(frames):
        plain.integrate(ROOM.observation(i, FRAMES))
    return plain.query(POINTS)


def _hold_next_frame(access: MapAccess, index: int) -> threading.Thread:
    """Start integrating frame ``index`` in a thread and return once it holds the map's lock."""
    _ENTERED.clear()
    _RELEASE.clear()
    worker = threading.Thread(target=access.integrate, args=(ROOM.observation(index, FRAMES),), daemon=True)
    worker.start()
    assert _ENTERED.wait(30.0)
    return worker


def _query_in_thread(access: MapAccess) -> tuple[threading.Thread, list[QueryResult]]:
    out: list[QueryResult] = []
    t = threading.Thread(target=lambda: out.append(access.query(POINTS)), daemon=True)
    t.start()
    return t, out


@pytest.mark.usefixtures("released")
def test_a_query_during_an_integrate_answers_the_previous_frame_without_waiting():
    access = _access(hold=30.0)
    for i in range(FRAMES - 1):
        access.query(POINTS[:1])  # a reader is about: each frame leaves a view
        access.integrate(ROOM.observation(i, FRAMES))
    before = _map_after(FRAMES - 1)
    worker = _hold_next_frame(access, FRAMES - 1)

    query, out = _query_in_thread(access)
    query.join(10.0)
    assert not query.is_alive(), "the query waited for the frame in flight"
    assert _same(out[0], before), "the query did not answer the map after the last complete frame"
    assert worker.is_alive()  # it really ran during the integrate

    _RELEASE.set()
    worker.join(30.0)
    after = access.query(POINTS)
    assert _same(after, _map_after(FRAMES))
    assert not _same(after, before)  # the frame changed the answers, so the test can tell the two maps apart
    counts = access.read_counts()
    assert counts.from_view >= 2 and counts.views == FRAMES


@pytest.mark.usefixtures("released")
def test_without_read_views_a_query_waits_for_the_frame_and_answers_the_new_map():
    access = _access(hold=0.0)
    for i in range(FRAMES - 1):
        access.query(POINTS[:1])
        access.integrate(ROOM.observation(i, FRAMES))
    worker = _hold_next_frame(access, FRAMES - 1)

    query, out = _query_in_thread(access)
    query.join(0.5)
    assert query.is_alive(), "the query answered while the frame was still in flight"
    _RELEASE.set()
    query.join(30.0)
    worker.join(30.0)
    assert _same(out[0], _map_after(FRAMES))
    assert access.read_counts().views == 0


@pytest.mark.usefixtures("released")
def test_no_views_are_taken_while_nobody_queries():
    access = _access(hold=30.0)
    for i in range(3):
        access.integrate(ROOM.observation(i, FRAMES))
        access.occupied_voxels(None)  # the published outputs read, but ask for no views
        access.bounds()
    assert access.read_counts().views == 0
    access.query(POINTS[:1])
    access.integrate(ROOM.observation(3, FRAMES))
    assert access.read_counts().views == 1


class _UncopyableMemory(HierarchicalMemory):
    """A memory holding something a deep copy refuses (a lock)."""

    def __init__(self, config: MapperConfig) -> None:
        super().__init__(config)
        self.guard = threading.Lock()


@pytest.mark.usefixtures("released")
def test_a_map_that_cannot_be_copied_still_integrates_and_answers(caplog):
    cfg = MapperConfig()
    cfg.node.read_view_hold = 30.0
    access = MapAccess(
        cfg, mapper=Mapper(cfg, memory=_UncopyableMemory(cfg)), tf=TransformBuffer(), tf_lock=threading.RLock()
    )
    for i in range(FRAMES):
        access.query(POINTS[:1])
        access.integrate(ROOM.observation(i, FRAMES))
    assert access.mapper.frames == FRAMES
    assert _same(access.query(POINTS), _map_after(FRAMES))
    assert access.read_counts().views == 0
    assert "copying the map for its readers failed" in caplog.text
