"""The GIL probe of /diagnostics (``gil_wait_ms.*``): it sees a thread that holds the GIL."""

from __future__ import annotations

import time

import pytest

from gem_occ_ros.pipeline.gil_probe import GilProbe


def _hold_gil(seconds: float) -> None:
    """Hold the GIL for about ``seconds``: one C call that never gives it up (builtin sum over a range)."""
    t0 = time.perf_counter()
    n = 10**6
    sum(range(n))
    per = time.perf_counter() - t0
    sum(range(int(n * seconds / max(per, 1e-6))))


def test_the_probe_reports_a_long_hold_of_the_gil():
    probe = GilProbe(period=0.005)
    assert probe.delays_ms() == {}
    probe.start()
    try:
        time.sleep(0.1)
        _hold_gil(0.3)
        time.sleep(0.05)
        d = probe.delays_ms()
    finally:
        probe.stop()
    assert d["max"] >= 150.0  # the probe could not run while the GIL was held


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="period must be > 0"):
        GilProbe(period=0.0)
