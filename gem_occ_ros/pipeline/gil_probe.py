"""How long a ready Python thread of the node waits before it runs: the GIL (and the cores) it shares.

The worker's Python between its numba kernels (which release the GIL) and the executor's callbacks (message
conversion, a query's points, the published outputs) all need the GIL. A probe thread sleeps a short period
again and again and records how late it wakes: that delay is what any short callback waits for the GIL behind
the other threads (plus the operating system's scheduling when both cores are busy). It is near zero in an
idle process.
"""

from __future__ import annotations

import threading
import time
from collections import deque

import numpy as np

__all__ = ["GilProbe"]


class GilProbe:
    """A daemon thread measuring its own wake-up delay.

    Args:
        period: Seconds it sleeps between two measurements.
        window: Measurements kept for the statistics (the most recent).
    """

    def __init__(self, *, period: float = 0.01, window: int = 500) -> None:
        if not period > 0 or window < 1:
            raise ValueError(f"period must be > 0 and window >= 1, got {period}, {window}")
        self._period = period
        self._delays: deque[float] = deque(maxlen=window)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="gem_occ_gil_probe", daemon=True)

    def start(self) -> None:
        """Start measuring."""
        self._thread.start()

    def stop(self) -> None:
        """Stop measuring (returns within one period)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)

    def _run(self) -> None:
        while not self._stop.is_set():
            t0 = time.perf_counter()
            time.sleep(self._period)
            self._delays.append(max(0.0, time.perf_counter() - t0 - self._period))

    def delays_ms(self) -> dict[str, float]:
        """``mean``, ``p95`` and ``max`` of the recent wake-up delays (ms); empty before the first."""
        d = np.array(self._delays, dtype=np.float64)
        if d.size == 0:
            return {}
        return {"mean": 1e3 * float(d.mean()), "p95": 1e3 * float(np.percentile(d, 95)), "max": 1e3 * float(d.max())}
