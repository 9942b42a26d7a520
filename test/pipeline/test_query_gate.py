"""The line service queries wait in: one at a time, in arrival order, bounded in length and in wait."""

from __future__ import annotations

import threading
import time

import pytest

from gem_occ_ros.errors import BusyError
from gem_occ_ros.pipeline.query_gate import QueryGate


def _hold(gate: QueryGate, release: threading.Event, entered: threading.Event) -> None:
    with gate.turn():
        entered.set()
        release.wait(10.0)


def test_queries_run_one_at_a_time_in_arrival_order():
    gate = QueryGate(max_waiting=8, max_wait=10.0)
    order: list[int] = []
    running = 0
    overlap = False
    lock = threading.Lock()
    release, entered = threading.Event(), threading.Event()
    first = threading.Thread(target=_hold, args=(gate, release, entered))
    first.start()
    assert entered.wait(5.0)

    def query(k: int) -> None:
        nonlocal running, overlap
        with gate.turn():
            with lock:
                running += 1
                overlap |= running > 1
                order.append(k)
            time.sleep(0.01)
            with lock:
                running -= 1

    threads = []
    for k in range(5):  # each joins the line before the next starts
        t = threading.Thread(target=query, args=(k,))
        t.start()
        threads.append(t)
        deadline = time.monotonic() + 5.0
        while gate.counts().waiting < k + 2 and time.monotonic() < deadline:
            time.sleep(0.002)
    release.set()
    for t in [first, *threads]:
        t.join(10.0)
    assert order == [0, 1, 2, 3, 4]
    assert not overlap
    c = gate.counts()
    assert (c.admitted, c.refused_full, c.refused_timeout, c.waiting) == (6, 0, 0, 0)


def test_a_full_line_refuses_at_once_and_says_busy():
    gate = QueryGate(max_waiting=2, max_wait=30.0)
    release, entered = threading.Event(), threading.Event()
    holder = threading.Thread(target=_hold, args=(gate, release, entered))
    holder.start()
    assert entered.wait(5.0)
    second = threading.Thread(target=_hold, args=(gate, release, threading.Event()))  # waits behind the holder
    second.start()
    while gate.counts().waiting < 2:
        time.sleep(0.002)
    t0 = time.monotonic()
    with pytest.raises(BusyError, match=r"busy: 2 queries in line \(node.max_waiting_queries = 2\)"), gate.turn():
        pass
    assert time.monotonic() - t0 < 1.0  # refused without waiting
    assert gate.counts().refused_full == 1
    release.set()
    holder.join(5.0)
    second.join(5.0)
    assert gate.counts().admitted == 2


def test_a_query_that_waits_too_long_is_refused_and_the_line_moves_on():
    gate = QueryGate(max_waiting=8, max_wait=0.2)
    release, entered = threading.Event(), threading.Event()
    holder = threading.Thread(target=_hold, args=(gate, release, entered))
    holder.start()
    assert entered.wait(5.0)
    t0 = time.monotonic()
    with pytest.raises(BusyError, match=r"no turn within 0.2 s \(node.query_wait_timeout\)"), gate.turn():
        pass
    assert 0.15 < time.monotonic() - t0 < 2.0
    release.set()
    holder.join(5.0)
    with gate.turn():  # the refused one left no trace in the line
        pass
    c = gate.counts()
    assert (c.admitted, c.refused_timeout, c.waiting) == (2, 1, 0)
    assert c.max_wait_s < 0.2


def test_an_error_inside_a_turn_frees_the_line():
    gate = QueryGate(max_waiting=1, max_wait=1.0)
    with pytest.raises(RuntimeError), gate.turn():
        raise RuntimeError("query failed")
    with gate.turn():
        pass
    assert gate.counts().admitted == 2


def test_bad_bounds_are_refused():
    with pytest.raises(ValueError, match="max_waiting"):
        QueryGate(max_waiting=0, max_wait=1.0)
