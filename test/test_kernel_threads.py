"""The kernels' thread count follows the configuration in whichever thread calls the Mapper."""

from __future__ import annotations

import threading

import numba
import numpy as np
import pytest

from gem_occ_ros.config import MapperConfig
from gem_occ_ros.data.box_room import BoxRoom
from gem_occ_ros.kernel_threads import max_kernel_threads, set_kernel_threads
from gem_occ_ros.mapper import Mapper

pytestmark = pytest.mark.skipif(max_kernel_threads() < 2, reason="needs NUMBA_NUM_THREADS >= 2")


def _in_thread(fn):
    """Run ``fn`` in a new thread; return what it returned (re-raising what it raised)."""
    out: dict[str, object] = {}

    def run() -> None:
        try:
            out["value"] = fn()
        except BaseException as exc:  # handed back to the test thread
            out["error"] = exc

    t = threading.Thread(target=run)
    t.start()
    t.join()
    err = out.get("error")
    if isinstance(err, BaseException):
        raise err
    return out["value"]


def test_a_worker_thread_integrates_with_the_configured_threads():
    cfg = MapperConfig()
    cfg.mapper.num_threads = 1
    mapper = Mapper(cfg)  # built here, in the test's thread
    room = BoxRoom(width=80, height=60)

    def integrate_then_count() -> int:
        assert numba.get_num_threads() == max_kernel_threads()  # a new thread starts with all of them
        mapper.integrate(room.observation(0, 4))
        return numba.get_num_threads()

    assert _in_thread(integrate_then_count) == 1


def test_query_threads_change_no_answer():
    mapper = Mapper(MapperConfig())
    room = BoxRoom(width=80, height=60)
    for i in range(4):
        mapper.integrate(room.observation(i, 4))
    pts = np.random.default_rng(0).uniform((0.2, 0.2, 0.2), (4.8, 3.8, 2.4), (3000, 3))
    one = _in_thread(lambda: mapper.query(pts, threads=1))
    two = _in_thread(lambda: mapper.query(pts, threads=2))
    for field in ("state", "label", "p_occ", "label_prob"):
        np.testing.assert_array_equal(getattr(one, field), getattr(two, field))
    (shape1, box1), (shape2, box2) = (
        _in_thread(lambda n=n: mapper.query_box(np.zeros(3), np.array([5.0, 4.0, 2.5]), 0.1, threads=n)) for n in (1, 2)
    )
    assert shape1 == shape2
    np.testing.assert_array_equal(box1.state, box2.state)
    np.testing.assert_array_equal(box1.p_occ, box2.p_occ)


def test_the_count_is_clamped_to_the_cores():
    assert _in_thread(lambda: set_kernel_threads(10_000)) == max_kernel_threads()
    assert _in_thread(lambda: set_kernel_threads(0)) == 1
