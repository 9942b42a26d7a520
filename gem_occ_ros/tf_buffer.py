"""A small TF buffer (no tf2_ros wheel exists): /tf and /tf_static, frame chains, interpolation.

Transforms are kept per child frame (a frame has one parent, as in tf2). Dynamic transforms keep
``cache_time`` seconds of history and are interpolated between stamps (linear translation, slerp
rotation); static transforms never expire and hold at every time. Lookups raise
:class:`TransformError` subclasses whose message says what is missing and by how much, so callers
can log a clear (rate-limited) warning instead of dropping silently.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

import numpy as np

from gem_occ_ros.errors import InputError
from gem_occ_ros.units import NS_PER_S

__all__ = [
    "ConnectivityError",
    "ExtrapolationError",
    "TransformBuffer",
    "TransformError",
    "matrix_from_tq",
    "quat_slerp",
]


class TransformError(InputError):
    """A transform cannot be looked up (base class)."""


class ConnectivityError(TransformError):
    """A frame is unknown, or the two frames are not in one tree."""


class ExtrapolationError(TransformError):
    """The stamp is outside the history of a dynamic transform of the chain.

    Attributes:
        future: True when the transform is not yet available (stamp after the latest sample), False
            when the stamp is older than the history kept.
    """

    def __init__(self, message: str, *, future: bool) -> None:
        super().__init__(message)
        self.future = future


def quat_slerp(q0: np.ndarray, q1: np.ndarray, a: float) -> np.ndarray:
    """Spherical interpolation of unit quaternions (x, y, z, w) at fraction ``a`` in [0, 1]."""
    dot = float(np.dot(q0, q1))
    if dot < 0.0:  # the shorter arc: q and -q are the same rotation
        q1, dot = -q1, -dot
    if dot > 0.9995:  # nearly parallel: lerp is exact to float precision and avoids dividing by sin(~0)
        q = q0 + a * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = math.acos(min(dot, 1.0))
    s = math.sin(theta)
    return (math.sin((1.0 - a) * theta) / s) * q0 + (math.sin(a * theta) / s) * q1


def matrix_from_tq(t: np.ndarray, q: np.ndarray) -> np.ndarray:
    """4x4 rigid transform from a translation (3,) and a unit quaternion (x, y, z, w)."""
    x, y, z, w = (float(v) for v in q)
    T = np.eye(4)
    T[:3, :3] = (
        (1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
        (2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
        (2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)),
    )
    T[:3, 3] = t
    return T


@dataclass
class _Edge:
    """Transforms parent <- child: static (one sample) or a time-sorted history."""

    parent: str
    static: bool
    stamps: list[int] = field(default_factory=list)
    samples: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)  # (translation, quaternion)


def _fmt(ns: int) -> str:
    return f"{ns / NS_PER_S:.3f} s"


class TransformBuffer:
    """Transforms from /tf and /tf_static, looked up between any two connected frames.

    Args:
        cache_time: Seconds of dynamic history kept behind the newest sample of each transform.
        tolerance: A stamp up to this many seconds outside a dynamic history uses the nearest sample.
    """

    def __init__(self, *, cache_time: float = 10.0, tolerance: float = 0.0) -> None:
        self._cache_ns = int(cache_time * NS_PER_S)
        self._tol_ns = int(tolerance * NS_PER_S)
        self._edges: dict[str, _Edge] = {}

    # ------------------------------------------------------------------ input
    def set_transform(
        self,
        parent: str,
        child: str,
        stamp_ns: int,
        translation: np.ndarray,
        quaternion: np.ndarray,
        *,
        static: bool = False,
    ) -> None:
        """Add parent <- child at ``stamp_ns`` (translation (3,), quaternion (x, y, z, w)).

        Raises:
            TransformError: empty or equal frame names, non-finite values or a zero quaternion.
        """
        parent, child = parent.lstrip("/"), child.lstrip("/")
        if not parent or not child:
            raise TransformError(f"transform {parent!r} -> {child!r}: frame ids must not be empty")
        if parent == child:
            raise TransformError(f"transform {parent!r} -> {child!r}: a frame cannot be its own parent")
        t = np.asarray(translation, dtype=np.float64).reshape(3)
        q = np.asarray(quaternion, dtype=np.float64).reshape(4)
        n = float(np.linalg.norm(q))
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))) or n < 1e-9:
            raise TransformError(f"transform {parent} -> {child}: non-finite values or a zero quaternion")
        q = q / n
        edge = self._edges.get(child)
        if edge is None or edge.static != static or edge.parent != parent:
            # tf2 semantics: a child has one parent; a new parent (or static <-> dynamic) replaces the old edge.
            edge = self._edges[child] = _Edge(parent=parent, static=static)
        if static:
            edge.stamps, edge.samples = [stamp_ns], [(t, q)]
            return
        i = bisect.bisect_left(edge.stamps, stamp_ns)
        if i < len(edge.stamps) and edge.stamps[i] == stamp_ns:
            edge.samples[i] = (t, q)
        else:
            edge.stamps.insert(i, stamp_ns)
            edge.samples.insert(i, (t, q))
        cut = bisect.bisect_left(edge.stamps, edge.stamps[-1] - self._cache_ns)
        if cut:
            del edge.stamps[:cut], edge.samples[:cut]

    def clear(self) -> None:
        """Forget every transform, static ones included."""
        self._edges.clear()

    def clear_dynamic(self) -> None:
        """Forget the history of /tf and keep /tf_static: a publisher of static transforms sends them once, at
        its start, so a new run of the dynamic ones (a restarted bag or simulation) still needs them."""
        for child in [c for c, e in self._edges.items() if not e.static]:
            del self._edges[child]

    # ----------------------------------------------------------------- lookup
    @property
    def frames(self) -> list[str]:
        """Every frame named by a transform, sorted."""
        names = set(self._edges) | {e.parent for e in self._edges.values()}
        return sorted(names)

    def latest_stamp(self) -> int | None:
        """Newest stamp of any dynamic transform (ns), or None."""
        stamps = [e.stamps[-1] for e in self._edges.values() if not e.static and e.stamps]
        return max(stamps) if stamps else None

    def can_transform(self, target: str, source: str, stamp_ns: int | None = None) -> bool:
        """True when :meth:`lookup` would succeed."""
        try:
            self.lookup(target, source, stamp_ns)
        except TransformError:
            return False
        return True

    def lookup(self, target: str, source: str, stamp_ns: int | None = None) -> np.ndarray:
        """The 4x4 transform taking points in ``source`` to ``target`` at ``stamp_ns``.

        Args:
            target: Frame the result maps into (e.g. ``map``).
            source: Frame the points are in (e.g. the camera optical frame).
            stamp_ns: Time in nanoseconds; None = the latest time every dynamic link of the chain has.

        Raises:
            ConnectivityError: a frame is unknown or the frames are not connected.
            ExtrapolationError: the stamp is before the history kept or after the newest transform.
        """
        target, source = target.lstrip("/"), source.lstrip("/")
        if target == source:
            return np.eye(4)
        up_s, up_t = self._chain(source), self._chain(target)
        # Common ancestor: the first frame of the source chain that is on the target chain.
        on_target = {f: i for i, f in enumerate(up_t)}
        common = next((f for f in up_s if f in on_target), None)
        if common is None:
            known = ", ".join(self.frames) or "none"
            for f in (source, target):
                if f not in self._edges and not any(e.parent == f for e in self._edges.values()):
                    raise ConnectivityError(f"frame {f!r} is unknown (known frames: {known})")
            raise ConnectivityError(
                f"frames {target!r} and {source!r} are not connected (roots {up_t[-1]!r} and {up_s[-1]!r})"
            )
        links_s = up_s[: up_s.index(common)]
        links_t = up_t[: on_target[common]]
        if stamp_ns is None:
            stamp_ns = self._latest_common(links_s + links_t)
        T_common_source = np.eye(4)
        for child in links_s:  # source -> ... -> common
            T_common_source = self._edge_at(child, stamp_ns, target, source) @ T_common_source
        T_common_target = np.eye(4)
        for child in links_t:
            T_common_target = self._edge_at(child, stamp_ns, target, source) @ T_common_target
        return _inv(T_common_target) @ T_common_source

    def _chain(self, frame: str) -> list[str]:
        chain = [frame]
        while chain[-1] in self._edges:
            parent = self._edges[chain[-1]].parent
            if parent in chain:  # a loop can only come from bad input; stop rather than spin
                break
            chain.append(parent)
        return chain

    def _latest_common(self, children: list[str]) -> int:
        dyn = [self._edges[c] for c in children if not self._edges[c].static]
        return min((e.stamps[-1] for e in dyn), default=0)

    def _edge_at(self, child: str, stamp_ns: int, target: str, source: str) -> np.ndarray:
        edge = self._edges[child]
        if edge.static:
            return matrix_from_tq(*edge.samples[0])
        stamps = edge.stamps
        first, last = stamps[0], stamps[-1]
        what = f"transform {target} <- {source} (link {edge.parent} -> {child})"
        if stamp_ns > last:
            if stamp_ns - last <= self._tol_ns:
                return matrix_from_tq(*edge.samples[-1])
            raise ExtrapolationError(
                f"{what} at {_fmt(stamp_ns)} is not yet available: newest is {_fmt(last)}, "
                f"{(stamp_ns - last) / NS_PER_S:.3f} s behind",
                future=True,
            )
        if stamp_ns < first:
            if first - stamp_ns <= self._tol_ns:
                return matrix_from_tq(*edge.samples[0])
            raise ExtrapolationError(
                f"{what} at {_fmt(stamp_ns)} is too old: oldest kept is {_fmt(first)} "
                f"({(first - stamp_ns) / NS_PER_S:.3f} s later; history {self._cache_ns / NS_PER_S:g} s)",
                future=False,
            )
        i = bisect.bisect_left(stamps, stamp_ns)
        if stamps[i] == stamp_ns:
            return matrix_from_tq(*edge.samples[i])
        (t0, q0), (t1, q1) = edge.samples[i - 1], edge.samples[i]
        a = (stamp_ns - stamps[i - 1]) / (stamps[i] - stamps[i - 1])
        return matrix_from_tq(t0 + a * (t1 - t0), quat_slerp(q0, q1, a))


def _inv(T: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    R = T[:3, :3]
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out
