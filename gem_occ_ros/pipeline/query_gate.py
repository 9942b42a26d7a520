"""Admission of service queries to the map: one at a time, in arrival order, with a bounded line.

Queries and the integrating worker share the map lock, so a query storm cannot run faster than one query at a
time, and a caller of a long line would wait past its own timeout and never learn why. The gate keeps the line
short instead: at most ``max_waiting`` queries wait (the rest are refused at once), none waits longer than
``max_wait`` seconds (it is refused when its time is up), and every refusal says "busy" with the reason, so a
client knows to call again. The worker is not in the line: it takes the map lock between two queries, so a
storm delays a frame by about one query, not by the whole line.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass

from gem_occ_ros.errors import BusyError

__all__ = ["GateCounts", "QueryGate"]


@dataclass(frozen=True)
class GateCounts:
    """What the gate has done since it was made.

    Attributes:
        admitted: Queries that got their turn.
        refused_full: Queries refused at once because ``max_waiting`` were already in line.
        refused_timeout: Queries refused after waiting ``max_wait`` seconds without their turn.
        waiting: Queries in line now (the running one included).
        max_wait_s: The longest any admitted query waited for its turn.
    """

    admitted: int
    refused_full: int
    refused_timeout: int
    waiting: int
    max_wait_s: float


class QueryGate:
    """A FIFO line of bounded length and bounded wait in front of the map.

    Args:
        max_waiting: Queries allowed in line at once (the running one included).
        max_wait: Seconds a query may wait for its turn.
        clock: Monotonic seconds.
    """

    def __init__(self, *, max_waiting: int, max_wait: float, clock: Callable[[], float] = time.monotonic) -> None:
        if max_waiting < 1 or not max_wait > 0:
            raise ValueError(f"max_waiting must be >= 1 and max_wait > 0, got {max_waiting}, {max_wait}")
        self.max_waiting = max_waiting
        self.max_wait = max_wait
        self._clock = clock
        self._cond = threading.Condition()
        self._line: deque[object] = deque()
        self._running: object | None = None
        self._admitted = self._refused_full = self._refused_timeout = 0
        self._max_wait_s = 0.0

    @contextlib.contextmanager
    def turn(self) -> Iterator[None]:
        """``with gate.turn():`` — run one query when its turn comes.

        Raises:
            BusyError: the line is full, or the turn did not come within ``max_wait`` seconds.
        """
        token = object()
        with self._cond:
            if len(self._line) >= self.max_waiting:
                self._refused_full += 1
                raise BusyError(
                    f"busy: {len(self._line)} queries in line (node.max_waiting_queries = {self.max_waiting}); "
                    "call again"
                )
            t0 = self._clock()
            self._line.append(token)
            while self._running is not None or self._line[0] is not token:
                left = t0 + self.max_wait - self._clock()
                if left <= 0:
                    self._line.remove(token)
                    self._refused_timeout += 1
                    self._cond.notify_all()  # the one behind may now be first
                    raise BusyError(
                        f"busy: no turn within {self.max_wait:g} s (node.query_wait_timeout), "
                        f"{len(self._line)} queries in line; call again"
                    )
                self._cond.wait(left)
            self._running = token
            self._admitted += 1
            self._max_wait_s = max(self._max_wait_s, self._clock() - t0)
        try:
            yield
        finally:
            with self._cond:
                self._line.popleft()
                self._running = None
                self._cond.notify_all()

    def counts(self) -> GateCounts:
        """The counters now."""
        with self._cond:
            return GateCounts(
                admitted=self._admitted,
                refused_full=self._refused_full,
                refused_timeout=self._refused_timeout,
                waiting=len(self._line),
                max_wait_s=self._max_wait_s,
            )
