"""Stamp synchronizer of the camera streams (message_filters has no wheel; this is the small one we need).

Per camera, each image waits for its other streams:

- ``camera_info`` and ``pose`` are required. A message with the image's exact stamp matches first, else
  the nearest one within ``slop``. With ``pose_lookup`` (``pose_source: tf``) the pose is looked up in
  the TF buffer at the image stamp instead.
- ``depth`` and ``semantic`` are optional: waited for up to ``optional_timeout`` while the stream is
  active (it published within ``idle_timeout``), then the frame goes on without them. One named in
  ``required`` (depth, when the predictor cannot work without it) is waited for as the required streams are,
  and a frame without it is dropped (``no_depth``).

Frames of all cameras within ``slop`` of one stamp form a group (pano-centric observation group);
a group missing a camera for ``timeout`` goes on partial. Timeouts run in message time (the newest
stamp seen, so offline replay is deterministic) and, when the caller passes ``now``, in wall time too.
Nothing is dropped silently: every dropped frame is counted in :attr:`StampSynchronizer.drops` by
reason and reported through ``on_drop``; messages that never matched an image are counted in
:attr:`StampSynchronizer.unused`.

Streams are assumed to arrive in stamp order each (as DDS delivers one publisher's messages); a message
after the image's stamp therefore settles the nearest match.
"""

from __future__ import annotations

import bisect
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

from gem_occ_ros.errors import GemOccError
from gem_occ_ros.units import NS_PER_S

__all__ = [
    "INPUT_ORDER",
    "OPTIONAL_STREAMS",
    "PUBLISH_ORDER",
    "STREAMS",
    "CameraFrame",
    "StampSynchronizer",
    "SyncedGroup",
]

STREAMS = ("image", "camera_info", "pose", "depth", "semantic")
"""The per-camera input streams, named as the node's topics ``<cam>/<stream>``."""
OPTIONAL_STREAMS = ("depth", "semantic")
"""The streams a frame goes on without (after ``optional_timeout``)."""
INPUT_ORDER = (*(s for s in STREAMS if s != "pose"), "pose")
"""STREAMS with pose last (the stream that ``pose_source: tf`` leaves out): the order of the replay's topic flags,
its topic routes and the node's subscriptions."""
PUBLISH_ORDER = (*STREAMS[1:], "image")
"""STREAMS with the image last, so that a frame's other messages are sent before the image that completes it."""
_MAX_BUFFER = 1000  # per stream: bounds memory if one stream runs without images


@dataclass
class CameraFrame:
    """One camera's messages matched to one image stamp.

    Attributes:
        camera: Camera namespace.
        stamp_ns: Image stamp in nanoseconds.
        frame_id: Image header frame id.
        image: The image message.
        camera_info: The matched CameraInfo message.
        pose: The matched PoseStamped message, or what ``pose_lookup`` returned (``pose_source: tf``).
        depth: Matched depth image or None.
        semantic: Matched semantic image or None.
    """

    camera: str
    stamp_ns: int
    frame_id: str
    image: Any
    camera_info: Any
    pose: Any
    depth: Any | None = None
    semantic: Any | None = None


@dataclass
class SyncedGroup:
    """Frames of one stamp across cameras, in the order of ``cameras``; ``complete`` when every camera is in."""

    stamp_ns: int
    frames: list[CameraFrame]
    complete: bool = True


@dataclass
class _Msg:
    stamp: int
    msg: Any
    used: bool = False


@dataclass
class _Pending:
    stamp: int
    image: Any
    frame_id: str
    wall: float | None


@dataclass
class _OpenGroup:
    stamp: int
    wall: float | None
    frames: dict[str, CameraFrame] = field(default_factory=dict)


class _Camera:
    def __init__(self) -> None:
        self.pending: list[_Pending] = []
        self.buffers: dict[str, list[_Msg]] = {s: [] for s in STREAMS if s != "image"}
        self.last_stamp: dict[str, int] = {}


class StampSynchronizer:
    """Matches image, camera_info, pose, depth and semantic by stamp, per camera, and groups cameras.

    Args:
        cameras: Camera namespaces; a group is complete when each has a frame.
        slop: Approximate-match window (s).
        timeout: Wait for required streams and for the cameras of a group (s).
        optional_timeout: Wait for optional streams (s).
        idle_timeout: A stream silent this long (s) (or never heard of for this long) is not waited for.
        camera_info_latest: Use the newest camera_info when none matches the stamp.
        max_pending: Images per camera waiting for their streams; more drop the oldest.
        pose_lookup: ``f(frame_id, stamp_ns) -> pose``, raising GemOccError while unavailable; replaces
            the pose stream (``pose_source: tf``).
        required: Optional streams that a frame cannot go on without.
        on_drop: ``f(reason, camera, detail)`` called for every dropped frame.
    """

    def __init__(
        self,
        cameras: Sequence[str],
        *,
        slop: float = 0.02,
        timeout: float = 0.5,
        optional_timeout: float = 0.1,
        idle_timeout: float = 2.0,
        camera_info_latest: bool = True,
        max_pending: int = 30,
        pose_lookup: Callable[[str, int], Any] | None = None,
        on_drop: Callable[[str, str, str], None] | None = None,
        required: Sequence[str] = (),
    ) -> None:
        if not cameras:
            raise ValueError("StampSynchronizer: needs at least one camera")
        if unknown := set(required) - set(OPTIONAL_STREAMS):
            raise ValueError(f"StampSynchronizer: required streams must be among {OPTIONAL_STREAMS}, got {unknown}")
        self._required = frozenset(required)
        self.cameras = list(cameras)
        self._slop = round(slop * NS_PER_S)
        self._timeout = round(timeout * NS_PER_S)
        self._opt_timeout = round(optional_timeout * NS_PER_S)
        self._idle = round(idle_timeout * NS_PER_S)
        self._timeout_s, self._opt_timeout_s = timeout, optional_timeout
        self._camera_info_latest = camera_info_latest
        self._max_pending = max_pending
        self._pose_lookup = pose_lookup
        self._on_drop = on_drop
        self._cams = {c: _Camera() for c in self.cameras}
        self._groups: list[_OpenGroup] = []
        self._clock: int | None = None  # newest stamp seen (message time)
        self._first: int | None = None
        self.drops: Counter[str] = Counter()
        """Dropped frames by reason (``no_pose``, ``no_tf``, ``no_camera_info``, ``duplicate``, ``sync_overflow``,
        ``reset``)."""
        self.missing: Counter[str] = Counter()
        """Frames that went on without an optional stream, by stream."""
        self.unused: Counter[str] = Counter()
        """Stream messages discarded without matching any image, by stream."""
        self.partial_groups = 0
        """Groups emitted without every camera."""
        self.received: Counter[str] = Counter()
        """Messages added, by ``camera/stream``."""

    # ------------------------------------------------------------------ input
    def advance(self, stamp_ns: int, *, now: float | None = None) -> list[SyncedGroup]:
        """Move message time forward (e.g. on /tf) and retry the waiting frames."""
        self._tick(stamp_ns)
        return self._resolve_all(now, final=False)

    def add(
        self, camera: str, stream: str, msg: Any, stamp_ns: int, *, frame_id: str = "", now: float | None = None
    ) -> list[SyncedGroup]:
        """Add one message; returns the groups it completed (usually zero or one).

        Args:
            camera: Camera namespace (one of ``cameras``).
            stream: One of :data:`STREAMS`.
            msg: The message (kept as is; the synchronizer reads nothing from it).
            stamp_ns: Its header stamp in nanoseconds.
            frame_id: Its header frame id (images: the camera frame looked up in TF).
            now: Wall time (s, monotonic) of arrival, for wall-clock timeouts; None offline.

        Raises:
            KeyError: unknown camera or stream.
        """
        cam = self._cams[camera]
        if stream not in STREAMS:
            raise KeyError(f"unknown stream {stream!r} (expected one of {', '.join(STREAMS)})")
        self.received[f"{camera}/{stream}"] += 1
        self._tick(stamp_ns)
        prev = cam.last_stamp.get(stream)
        cam.last_stamp[stream] = stamp_ns if prev is None else max(prev, stamp_ns)
        if stream == "image":
            self._add_image(camera, cam, _Pending(stamp_ns, msg, frame_id, now))
        elif stream == "pose" and self._pose_lookup is not None:
            self.unused["pose"] += 1  # pose_source tf: a pose topic is not used
        else:
            buf = cam.buffers[stream]
            stamps = [m.stamp for m in buf]
            i = bisect.bisect_right(stamps, stamp_ns)
            if i and stamps[i - 1] == stamp_ns:
                buf[i - 1] = _Msg(stamp_ns, msg)  # a repeated stamp replaces the earlier message
            else:
                buf.insert(i, _Msg(stamp_ns, msg))
        out = self._resolve_all(now, final=False)
        self._prune()
        return out

    def poll(self, now: float | None = None) -> list[SyncedGroup]:
        """Retry the waiting frames, applying wall-clock timeouts when ``now`` is given (call periodically)."""
        return self._resolve_all(now, final=False)

    def flush(self) -> list[SyncedGroup]:
        """Decide every waiting frame with what has arrived (end of input) and emit every open group."""
        out = self._resolve_all(None, final=True)
        out += self._emit_groups(None, final=True)
        for cam in self._cams.values():
            for stream, buf in cam.buffers.items():
                self.unused[stream] += sum(not m.used for m in buf)
                buf.clear()
        return out

    def reset(self) -> None:
        """Forget every waiting image, open group and buffered message, and message time (stamps went backwards).

        The counters are kept: waiting images are dropped as ``reset``, buffered messages that never matched an
        image are counted in :attr:`unused`.
        """
        waiting = [(c, p.stamp) for c, cam in self._cams.items() for p in cam.pending]
        waiting += [(c, f.stamp_ns) for g in self._groups for c, f in g.frames.items()]
        for cam in self._cams.values():
            for stream, buf in cam.buffers.items():
                self.unused[stream] += sum(not m.used for m in buf)
                buf.clear()
            cam.pending.clear()
            cam.last_stamp.clear()
        self._groups.clear()
        for camera, stamp in waiting:
            self._drop("reset", camera, f"the image at {stamp / NS_PER_S:.6f} s was waiting when the input was reset")
        self._clock = None
        self._first = None

    def pending_count(self) -> int:
        """Images still waiting for their streams or their group."""
        return sum(len(c.pending) for c in self._cams.values()) + sum(len(g.frames) for g in self._groups)

    # --------------------------------------------------------------- internals
    def _tick(self, stamp_ns: int) -> None:
        if self._clock is None or stamp_ns > self._clock:
            self._clock = stamp_ns
        if self._first is None:
            self._first = stamp_ns

    def _drop(self, reason: str, camera: str, detail: str) -> None:
        self.drops[reason] += 1
        if self._on_drop is not None:
            self._on_drop(reason, camera, detail)

    def _add_image(self, camera: str, cam: _Camera, p: _Pending) -> None:
        stamps = [q.stamp for q in cam.pending]
        i = bisect.bisect_left(stamps, p.stamp)
        if i < len(stamps) and stamps[i] == p.stamp:
            self._drop("duplicate", camera, f"a second image with stamp {p.stamp / NS_PER_S:.6f} s")
            return
        cam.pending.insert(i, p)
        if len(cam.pending) > self._max_pending:
            old = cam.pending.pop(0)
            self._drop(
                "sync_overflow",
                camera,
                f"more than {self._max_pending} images waiting; dropped {old.stamp / NS_PER_S:.6f} s",
            )

    def _timed_out(self, stamp: int, wall: float | None, now: float | None, limit: int, limit_s: float) -> bool:
        if self._clock is not None and self._clock - stamp > limit:
            return True
        return now is not None and wall is not None and now - wall > limit_s

    def _active(self, cam: _Camera, stream: str) -> bool:
        """Whether a stream is expected to deliver: heard from recently, or not yet idle since start-up."""
        assert self._clock is not None
        last = cam.last_stamp.get(stream)
        if last is None:  # never heard of: waited for only during the first idle_timeout after start-up
            return self._first is not None and self._clock - self._first < self._idle
        return self._clock - last <= self._idle

    def _match(self, buf: list[_Msg], t: int, final: bool) -> tuple[_Msg | None, bool]:
        """(nearest message within slop or None, whether that is settled)."""
        stamps = [m.stamp for m in buf]
        i = bisect.bisect_left(stamps, t)
        if i < len(stamps) and stamps[i] == t:
            return buf[i], True
        best, best_dt = None, None
        for j in (i - 1, i):
            if 0 <= j < len(buf):
                dt = abs(stamps[j] - t)
                if dt <= self._slop and (best_dt is None or dt < best_dt):
                    best, best_dt = buf[j], dt
        return best, final or i < len(stamps)

    def _resolve(
        self, camera: str, cam: _Camera, p: _Pending, now: float | None, final: bool
    ) -> CameraFrame | Literal["wait"] | tuple[str, str]:
        """A CameraFrame, "wait", or a drop reason with its detail."""
        req_out = final or self._timed_out(p.stamp, p.wall, now, self._timeout, self._timeout_s)
        opt_out = final or self._timed_out(p.stamp, p.wall, now, self._opt_timeout, self._opt_timeout_s)
        used: list[_Msg] = []
        wait = False
        t_s = f"{p.stamp / NS_PER_S:.6f} s"

        # camera_info (required; the newest one serves when none matches and that is allowed)
        buf = cam.buffers["camera_info"]
        m, settled = self._match(buf, p.stamp, req_out)
        info = None
        if m is not None and settled:
            info = m.msg
            used.append(m)
        elif m is not None or (not settled and self._active(cam, "camera_info")):
            wait = True  # a nearer (or any) camera_info may still come
        elif buf and self._camera_info_latest:
            info = buf[-1].msg
            buf[-1].used = True
        elif settled:
            return ("no_camera_info", f"no camera_info within {self._slop / NS_PER_S:g} s of the image at {t_s}")
        else:
            wait = True

        # pose: topic (required, matched by stamp) or TF lookup at the image stamp
        pose = None
        if self._pose_lookup is not None:
            try:
                pose = self._pose_lookup(p.frame_id, p.stamp)
            except GemOccError as exc:
                if req_out:
                    return ("no_tf", f"image at {t_s}: {exc}")
                wait = True
        else:
            m, settled = self._match(cam.buffers["pose"], p.stamp, req_out)
            if m is not None and settled:
                pose = m.msg
                used.append(m)
            elif settled:
                return ("no_pose", f"no pose within {self._slop / NS_PER_S:g} s of the image at {t_s}")
            else:
                wait = True

        extras: dict[str, Any] = {}
        for stream in OPTIONAL_STREAMS:
            extras[stream] = None
            required = stream in self._required
            if not required and not self._active(cam, stream):
                continue
            m, settled = self._match(cam.buffers[stream], p.stamp, req_out if required else opt_out)
            if m is not None and settled:
                extras[stream] = m.msg
                used.append(m)
            elif required and settled:
                return (f"no_{stream}", f"no {stream} image within {self._slop / NS_PER_S:g} s of the image at {t_s}")
            elif not settled:
                wait = True
        if wait:
            return "wait"
        for m in used:
            m.used = True
        for stream in OPTIONAL_STREAMS:
            if extras[stream] is None and (cam.last_stamp.get(stream) is not None):
                self.missing[stream] += 1
        return CameraFrame(camera, p.stamp, p.frame_id, p.image, info, pose, extras["depth"], extras["semantic"])

    def _resolve_all(self, now: float | None, final: bool) -> list[SyncedGroup]:
        if self._clock is None:
            return []
        for camera, cam in self._cams.items():
            keep: list[_Pending] = []
            for p in cam.pending:
                r = self._resolve(camera, cam, p, now, final)
                if r == "wait":
                    keep.append(p)
                elif isinstance(r, CameraFrame):
                    self._add_to_group(r, p.wall)
                else:
                    self._drop(r[0], camera, r[1])
            cam.pending = keep
        return self._emit_groups(now, final)

    def _add_to_group(self, frame: CameraFrame, wall: float | None) -> None:
        for g in self._groups:
            if abs(g.stamp - frame.stamp_ns) <= self._slop and frame.camera not in g.frames:
                g.frames[frame.camera] = frame
                return
        g = _OpenGroup(frame.stamp_ns, wall)
        g.frames[frame.camera] = frame
        i = bisect.bisect_right([x.stamp for x in self._groups], frame.stamp_ns)
        self._groups.insert(i, g)

    def _emit_groups(self, now: float | None, final: bool) -> list[SyncedGroup]:
        out: list[SyncedGroup] = []
        keep: list[_OpenGroup] = []
        for g in self._groups:
            complete = len(g.frames) == len(self.cameras)
            if complete or final or self._timed_out(g.stamp, g.wall, now, self._timeout, self._timeout_s):
                frames = [g.frames[c] for c in self.cameras if c in g.frames]
                if not complete:
                    self.partial_groups += 1
                out.append(SyncedGroup(g.stamp, frames, complete))
            else:
                keep.append(g)
        self._groups = keep
        return out

    def _prune(self) -> None:
        """Forget stream messages too old to match any image still to come (counted when never used)."""
        assert self._clock is not None
        horizon = self._clock - max(self._timeout, self._opt_timeout) - self._slop
        for cam in self._cams.values():
            oldest = min((p.stamp for p in cam.pending), default=self._clock)
            cut_t = min(horizon, oldest - self._slop)
            for stream, buf in cam.buffers.items():
                cut = bisect.bisect_left([m.stamp for m in buf], cut_t)
                cut = max(cut, len(buf) - _MAX_BUFFER)
                if stream == "camera_info":
                    cut = min(cut, len(buf) - 1)  # keep the newest for camera_info_latest
                if cut > 0:
                    self.unused[stream] += sum(not m.used for m in buf[:cut])
                    del buf[:cut]
