"""The pipeline's counters, their snapshot for /diagnostics and summaries, and its rate-limited warnings."""

from __future__ import annotations

import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field

from gem_occ_ros.pipeline.map_access import ReadCounts

__all__ = ["DROP_REASONS", "Counters", "PipelineStats", "RateLimitedLog"]

DROP_REASONS: dict[str, str] = {
    "bad_message": "a message that cannot be read (no usable header, bad data length, pose not in the map frame ...)",
    "unknown_camera": "a message for a camera not in ``cameras``",
    "size_mismatch": "image, depth, semantic and camera_info sizes differ",
    "bad_encoding": "an encoding that is unknown or wrong for the stream",
    "bad_step": "``Image.step`` smaller than width x bytes per pixel",
    "bad_depth": "a depth image without one valid pixel (all zero, NaN, inf or negative)",
    "bad_intrinsics": "a camera_info with zero or negative focal length, NaN, or a K that is not pinhole",
    "bad_pose": "a pose with NaN or inf, or a quaternion whose norm is off 1 by more than ``QUAT_TOL``",
    "pose_jump": "a pose moving faster than ``node.max_pose_speed`` from the camera's previous frame",
    "stamp_backwards": "an image older than the newest one of its camera (``node.stamp_backwards: reject``)",
    "bad_labels": "a semantic image with ids other than 0..11 and 255 (after ``node.label_map``)",
    "no_camera_info": "no camera_info for the image within the synchronizer's timeout",
    "no_pose": "no pose for the image within the synchronizer's timeout",
    "no_tf": "no TF for the image's pose",
    "no_depth": "no depth image for the image within the synchronizer's timeout (``predictor.mode: oracle`` needs it)",
    "duplicate": "a second image with the same stamp",
    "sync_overflow": "more images waiting for their streams than ``node.max_pending``",
    "queue_full": "the worker is behind (``node.queue_policy: drop_oldest``)",
    "superseded": "the worker is busy (``node.queue_policy: keep_latest``)",
    "integrate_error": "integrating the frame failed",
    "reset": "frames still queued when the map was reset",
    "shutdown": "frames still queued at shutdown",
}
"""Every reason a frame or message is dropped for: the keys of ``PipelineStats.drops`` (``dropped.<reason>`` in
/diagnostics)."""


class RateLimitedLog:
    """Emit a message per key at most once per ``period`` seconds, saying how many were suppressed."""

    def __init__(
        self, emit: Callable[[str], None], *, period: float = 5.0, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self._emit, self._period, self._clock = emit, period, clock
        self._last: dict[str, float] = {}
        self._suppressed: Counter[str] = Counter()

    def __call__(self, key: str, message: str) -> None:
        now = self._clock()
        last = self._last.get(key)
        if last is not None and now - last < self._period:
            self._suppressed[key] += 1
            return
        n = self._suppressed.pop(key, 0)
        self._last[key] = now
        self._emit(
            message + (f" ({n} more like this in the last {now - last:.0f} s)" if n and last is not None else "")
        )


@dataclass
class PipelineStats:
    """A consistent snapshot of the pipeline counters (for /diagnostics and summaries).

    Attributes:
        received: Messages received by ``camera/stream`` (and ``tf`` / ``tf_static``).
        frames_synced: Frames (observations or groups) that left the synchronizer.
        integrated: Frames integrated into the map.
        drops: Dropped frames by reason.
        unused_messages: Stream messages that never matched an image, by stream.
        missing_optional: Frames that went on without an optional stream, by stream.
        partial_groups: Groups integrated without every camera.
        queue_length: Frames waiting for the worker.
        latency_last / latency_mean / latency_max: Integrate time (s) over the recent window.
        stage_ms: Mean time (ms) of each stage of an integrate over the same window: ``predictor``,
            ``wait_map`` (waiting for the map's lock, held by queries and the outputs), the memory's own
            stages (``evidence``, ``free_space``, ``match_fuse``, ``maintenance``, ``cache``, ``hierarchy``) and
            ``total``.
        num_gaussians: Gaussians in the map.
        memory_mb: Map memory (MB).
        map_version: Increments on every change of the map (integrate, reset, load).
        frame_ms: Mean time (ms) of a frame's path outside its integrate, over recent frames: ``convert`` (its
            messages to an Observation, in the input callback), ``queued`` (waiting for the worker) and
            ``worker_off_cpu`` (the part of the integrate the worker thread was not running: waiting for the
            GIL, for a core, or for numba's other threads).
        reads: How the map's readers were served (:class:`~gem_occ_ros.pipeline.map_access.ReadCounts`), or None.
    """

    received: dict[str, int]
    frames_synced: int
    integrated: int
    drops: dict[str, int]
    unused_messages: dict[str, int]
    missing_optional: dict[str, int]
    partial_groups: int
    queue_length: int
    latency_last: float
    latency_mean: float
    latency_max: float
    num_gaussians: int
    memory_mb: float
    map_version: int
    stage_ms: dict[str, float] = field(default_factory=dict)
    frame_ms: dict[str, float] = field(default_factory=dict)
    reads: ReadCounts | None = None

    @property
    def dropped(self) -> int:
        """Total dropped frames."""
        return sum(self.drops.values())


class Counters:
    """What the ingest and the worker count, behind one lock (the input lock, which both hold while counting).

    Args:
        warn: Receives a rate-limited warning per dropped frame (keyed by reason).
    """

    def __init__(self, warn: RateLimitedLog) -> None:
        self.lock = threading.RLock()
        self.warn = warn
        self.received: Counter[str] = Counter()
        self.drops: Counter[str] = Counter()
        self.frames_synced = 0
        self.integrated = 0
        self.latencies: deque[float] = deque(maxlen=100)
        self.stage_ms: deque[dict[str, float]] = deque(maxlen=100)  # IntegrateStats.ms of the same frames
        self.frame_ms: deque[dict[str, float]] = deque(maxlen=100)  # the frame's path outside the integrate
        self.convert_ms: deque[float] = deque(maxlen=100)  # messages to an Observation (ingest), per frame

    def drop(self, reason: str, detail: str, n: int = 1) -> None:
        """Count ``n`` frames dropped for ``reason`` and warn; the caller holds :attr:`lock`."""
        self.drops[reason] += n
        self.warn(reason, f"dropped {n} frame(s) ({reason}): {detail}")
