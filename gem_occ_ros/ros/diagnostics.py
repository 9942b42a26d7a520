"""/diagnostics of ``gem_occ_node``: input rates, integrate rate and latency, drops by reason, map size."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from gem_occ_ros.pipeline import PipelineStats

if TYPE_CHECKING:
    from builtin_interfaces.msg import Time

__all__ = ["DiagnosticsReporter"]


def _kv(key: str, value: object) -> KeyValue:
    if isinstance(value, float):
        value = f"{value:.3f}"
    return KeyValue(key=key, value=str(value))


class DiagnosticsReporter:
    """Turns successive PipelineStats snapshots into DiagnosticArrays with rates over the last period.

    Args:
        name: Status name prefix (the node name).
    """

    def __init__(self, name: str) -> None:
        self._name = name
        self._prev: PipelineStats | None = None
        self._prev_t = 0.0

    def build(
        self, stats: PipelineStats, now: float, *, stamp: Time, extra: Mapping[str, object] | None = None
    ) -> DiagnosticArray:
        """The DiagnosticArray for ``stats`` taken at monotonic time ``now`` (s); ``stamp`` is its header stamp."""
        prev, dt = self._prev, now - self._prev_t
        self._prev, self._prev_t = stats, now

        def rate(cur: int, old: int) -> float:
            return (cur - old) / dt if prev is not None and dt > 0 else 0.0

        new_drops = {k: v - (prev.drops.get(k, 0) if prev else 0) for k, v in stats.drops.items()}
        new_drops = {k: v for k, v in new_drops.items() if v > 0}
        integ_rate = rate(stats.integrated, prev.integrated if prev else 0)
        synced_rate = rate(stats.frames_synced, prev.frames_synced if prev else 0)

        status = DiagnosticStatus(name=f"{self._name}: pipeline", hardware_id=self._name)
        if new_drops.get("integrate_error"):
            status.level, status.message = DiagnosticStatus.ERROR, "frames fail to integrate"
        elif new_drops:
            parts = ", ".join(f"{k} {v}" for k, v in sorted(new_drops.items()))
            status.level, status.message = DiagnosticStatus.WARN, f"dropping frames ({parts})"
        elif stats.integrated == 0:
            status.level, status.message = DiagnosticStatus.OK, "waiting for input"
        else:
            status.level, status.message = DiagnosticStatus.OK, f"integrating at {integ_rate:.1f} Hz"
        values = [
            _kv("integrated_hz", integ_rate),
            _kv("synced_hz", synced_rate),
            _kv("integrated", stats.integrated),
            _kv("frames_synced", stats.frames_synced),
            _kv("dropped", stats.dropped),
            _kv("drop_rate", stats.dropped / max(1, stats.dropped + stats.integrated)),
            _kv("queue_length", stats.queue_length),
            _kv("integrate_ms_last", 1e3 * stats.latency_last),
            _kv("integrate_ms_mean", 1e3 * stats.latency_mean),
            _kv("integrate_ms_max", 1e3 * stats.latency_max),
            _kv("gaussians", stats.num_gaussians),
            _kv("memory_mb", stats.memory_mb),
            _kv("partial_groups", stats.partial_groups),
            _kv("map_version", stats.map_version),
        ]
        values += [_kv(f"integrate_ms_mean.{k}", v) for k, v in stats.stage_ms.items()]
        values += [_kv(f"frame_ms_mean.{k}", v) for k, v in stats.frame_ms.items()]
        if stats.reads is not None:
            r = stats.reads
            values += [
                _kv("reads.from_view", r.from_view),
                _kv("reads.from_map", r.from_map),
                _kv("reads.wait_ms_max", r.wait_ms_max),
                _kv("read_views", r.views),
            ]
        values += [_kv(f"dropped.{k}", v) for k, v in sorted(stats.drops.items())]
        for key, n in sorted(stats.received.items()):
            values.append(_kv(f"rate_hz.{key}", rate(n, prev.received.get(key, 0) if prev else 0)))
            values.append(_kv(f"received.{key}", n))
        values += [_kv(f"unused.{k}", v) for k, v in sorted(stats.unused_messages.items())]
        values += [_kv(f"missing.{k}", v) for k, v in sorted(stats.missing_optional.items())]
        values += [_kv(k, v) for k, v in (extra or {}).items()]
        status.values = values
        arr = DiagnosticArray()
        arr.header.stamp = stamp
        arr.status = [status]
        return arr
