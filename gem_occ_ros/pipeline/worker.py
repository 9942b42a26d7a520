"""The worker's side: the queue of synchronized frames, its drop policy, and integrating them into the map.

Realtime (the node) the queue drops per ``node.queue_policy``; offline it applies back-pressure (the oldest
frame is integrated inline when the queue is full), so a replay is complete and deterministic.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque

from gem_occ_ros.errors import GemOccError
from gem_occ_ros.node_config import NodeConfig
from gem_occ_ros.pipeline.map_access import MapAccess
from gem_occ_ros.pipeline.stats import Counters
from gem_occ_ros.types import Observation, ObservationGroup

__all__ = ["FrameQueue"]

_log = logging.getLogger("gem_occ_ros.pipeline")


class FrameQueue:
    """Frames waiting for the worker, and the worker's step that integrates one.

    Args:
        node: The ``node`` section (queue_size, queue_policy).
        realtime: Drop per the policy (True) or apply back-pressure (False).
        counters: Counted into under ``counters.lock``, which is also the lock of the queue.
        map_access: The map the frames are integrated into.
    """

    def __init__(self, node: NodeConfig, *, realtime: bool, counters: Counters, map_access: MapAccess) -> None:
        self._node = node
        self._realtime = realtime
        self._counters = counters
        self._map = map_access
        self._ready = threading.Condition(counters.lock)
        self._queue: deque[tuple[Observation | ObservationGroup, float]] = deque()  # (frame, perf_counter at push)
        self._busy = False

    def __len__(self) -> int:
        return len(self._queue)

    @property
    def busy(self) -> bool:
        """True while a frame is being integrated."""
        return self._busy

    def push(self, item: Observation | ObservationGroup) -> None:
        """Queue a frame (the caller holds ``counters.lock``), dropping or integrating older ones per the policy."""
        nc = self._node
        if not self._realtime:
            # Back-pressure: integrate inline rather than drop, so replay is complete and deterministic.
            while len(self._queue) >= nc.queue_size:
                self._integrate(*self._queue.popleft())
        elif nc.queue_policy == "keep_latest" and self._queue:
            n = len(self._queue)
            self._queue.clear()
            self._counters.drop("superseded", f"the worker is busy; {n} waiting frame(s) replaced by a newer one", n)
        elif len(self._queue) >= nc.queue_size:
            old, _ = self._queue.popleft()
            self._counters.drop("queue_full", f"the worker is behind; dropped the frame at {old.stamp:.6f} s")
        self._queue.append((item, time.perf_counter()))
        self._ready.notify()

    def process_next(self, timeout: float | None = 0.0) -> bool:
        """Integrate the oldest queued frame; returns False when none came within ``timeout`` seconds.

        Args:
            timeout: 0 = do not wait, None = wait until a frame or :meth:`wake`.
        """
        with self._counters.lock:
            if not self._queue and timeout != 0.0:
                self._ready.wait(timeout)
            if not self._queue:
                return False
            item, pushed = self._queue.popleft()
            self._busy = True
        try:
            self._integrate(item, pushed)
        finally:
            with self._counters.lock:
                self._busy = False
        return True

    def wake(self) -> None:
        """Wake a worker blocked in :meth:`process_next` (at shutdown)."""
        with self._counters.lock:
            self._ready.notify_all()

    def discard(self, reason: str) -> int:
        """Drop (and count) every queued frame; returns how many."""
        with self._counters.lock:
            n = len(self._queue)
            self._queue.clear()
            if n:
                self._counters.drop(reason, "frames still queued", n)
            return n

    def _integrate(self, item: Observation | ObservationGroup, pushed: float) -> None:
        c = self._counters
        t0 = time.perf_counter()
        cpu0 = time.thread_time()
        try:
            stats = self._map.integrate(item)
        except GemOccError as exc:
            with c.lock:
                c.drop("integrate_error", f"frame at {item.stamp:.6f} s: {exc}")
            return
        except Exception as exc:
            # A bug in one frame must not stop the worker; count it and say so loudly (rate-limited).
            _log.exception("integrating the frame at %.6f s failed", item.stamp)
            with c.lock:
                c.drop("integrate_error", f"frame at {item.stamp:.6f} s: {type(exc).__name__}: {exc}")
            return
        dt = time.perf_counter() - t0
        cpu = time.thread_time() - cpu0
        with c.lock:
            c.integrated += 1
            c.latencies.append(dt)
            c.stage_ms.append(dict(stats.ms))
            # Beside the stages: how long the frame waited in the queue, and how much of its integrate the
            # worker thread itself was off the CPU (waiting for the GIL, a core, or numba's other threads).
            c.frame_ms.append({"queued": 1e3 * (t0 - pushed), "worker_off_cpu": 1e3 * max(0.0, dt - cpu)})
