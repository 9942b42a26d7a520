"""Publish a bag into the live ROS 2 graph (``gem-occ play``): original stamps, ``/clock``, latched ``/tf_static``.

Messages are published as the raw CDR bytes stored in the bag (``Publisher.publish(bytes)``, what
``ros2 bag play`` does): no deserialization at all, so stamps and contents are exactly those recorded. A topic
is skipped, with a message, when its type is not importable here or the bag's definition of it differs from
this ROS 2's (e.g. a Humble ``sensor_msgs/msg/Range``): its bytes would not match the local type.

rclpy is imported only when a player is created, so this module imports without ROS 2.
"""

from __future__ import annotations

import importlib
import sys
import time
from collections.abc import Callable, Collection
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from gem_occ_ros.bag.reader import BagReader
from gem_occ_ros.bag.records import TopicInfo
from gem_occ_ros.errors import DataError
from gem_occ_ros.units import NS_PER_S

_MATCH_GRACE_S = 0.5

__all__ = ["PlayReport", "Player", "message_class"]

_PLAIN_PERIOD = 5.0  # s between progress lines when the output is not a terminal
_CLOCK_PERIOD = 0.01  # s of wall time between /clock messages at most (100 Hz), as ros2 bag play --clock 100


def message_class(msgtype: str) -> type:
    """The rclpy class of ``pkg/msg/Name`` (or ``pkg/srv/Name_Event``).

    Raises:
        DataError: the interface package is not installed here.
    """
    parts = msgtype.split("/")
    if len(parts) != 3:
        raise DataError(f"{msgtype}: not a pkg/kind/Name type")
    pkg, kind, name = parts
    try:
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ImportError, AttributeError) as exc:
        raise DataError(f"{msgtype}: no such message type in this ROS 2 installation") from exc


@dataclass
class PlayReport:
    """What was published: messages per topic, skipped topics with reasons, loops, wall time."""

    published: dict[str, int] = field(default_factory=dict)
    skipped_topics: dict[str, str] = field(default_factory=dict)
    loops: int = 0
    wall_s: float = 0.0
    bag_s: float = 0.0

    @property
    def total(self) -> int:
        """Messages published."""
        return sum(self.published.values())


def _qos_for(info: TopicInfo, *, latched: bool) -> Any:
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    offered = info.offered_qos[0] if info.offered_qos else None
    best_effort = offered is not None and getattr(offered.reliability, "name", "") == "BEST_EFFORT"
    if latched:
        # Every /tf_static message (each may carry other frames) stays available to late subscribers.
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=max(1, info.count or 1),
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=max(10, getattr(offered, "depth", 10) or 10),
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


class Player:
    """Plays one bag into the ROS 2 graph of an rclpy context.

    Args:
        path: The bag (folder or file, as ``BagReader`` reads).
        rate: Playback speed factor; 0 publishes as fast as possible.
        loop: Start again at the end until interrupted.
        clock: Publish ``/clock`` (rosgraph_msgs/Clock) with the bag time, for ``use_sim_time``.
        topics: Only these topics (default: all readable).
        wait_for: Topics that must have a subscriber before playback starts.
        wait_timeout: Seconds to wait for them.
        progress: Stream for the progress line (None = quiet).
        warn: Receives one-line messages about skipped topics.
        context: rclpy context (default: the global one, initialised here if needed).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        rate: float = 1.0,
        loop: bool = False,
        clock: bool = True,
        topics: Collection[str] | None = None,
        wait_for: Collection[str] = (),
        wait_timeout: float = 30.0,
        progress: TextIO | None = sys.stderr,
        warn: Callable[[str], None] | None = None,
        context: Any = None,
        node_name: str = "gem_occ_player",
    ) -> None:
        if not rate >= 0:
            raise DataError(f"rate: must be >= 0, got {rate}")
        self.path = Path(path)
        self.rate, self.loop, self.clock = rate, loop, clock
        self.only = set(topics) if topics is not None else None
        self.wait_for, self.wait_timeout = list(wait_for), wait_timeout
        self.progress = progress
        self._last_plain = -1e9  # monotonic time of the last plain (non-terminal) progress line
        self.warn = warn or (lambda m: print(f"gem-occ play: {m}", file=sys.stderr))
        self.context = context
        self.node_name = node_name
        self.report = PlayReport()

    def _publishers(self, node: Any, bag: BagReader) -> dict[str, Any]:
        pubs: dict[str, Any] = {}
        assert bag.types is not None
        for name, info in sorted(bag.topics.items()):
            if self.only is not None and name not in self.only:
                continue
            reason = None
            if info.serialization_format != "cdr":
                reason = f"serialization format {info.serialization_format!r} is not CDR"
            elif info.msgtype in bag.types.differs:
                reason = f"the bag's {info.msgtype} differs from this ROS 2's definition"
            else:
                try:
                    cls = message_class(info.msgtype)
                except DataError as exc:
                    reason = str(exc)
            if reason is not None:
                self.report.skipped_topics[name] = reason
                self.warn(f"skipping topic {name}: {reason}")
                continue
            pubs[name] = node.create_publisher(cls, name, _qos_for(info, latched=name == "/tf_static"))
        return pubs

    def _wait_for_subscribers(self, pubs: dict[str, Any]) -> None:
        missing = [t for t in self.wait_for if t not in pubs]
        if missing:
            raise DataError(f"--wait-for topic(s) {', '.join(missing)} are not played from {self.path}")
        deadline = time.monotonic() + self.wait_timeout
        while (waiting := [t for t in self.wait_for if pubs[t].get_subscription_count() == 0]) and (
            time.monotonic() < deadline
        ):
            time.sleep(0.05)
        if waiting:
            self.warn(f"no subscriber on {', '.join(waiting)} after {self.wait_timeout:.0f} s; playing anyway")
        elif self.wait_for:
            # A publisher sees the match before the subscriber has matched it back; a first best-effort sample
            # sent in between is lost. Give the other side's discovery a moment.
            time.sleep(_MATCH_GRACE_S)

    def run(self) -> PlayReport:
        """Play (until the end, or forever with ``loop``); returns what was published."""
        import rclpy
        from rosgraph_msgs.msg import Clock

        own_init = False
        ctx = self.context
        if ctx is None and not rclpy.ok():
            rclpy.init()
            own_init = True
        node = rclpy.create_node(self.node_name, context=ctx) if ctx is not None else rclpy.create_node(self.node_name)
        t_start = time.monotonic()
        try:
            with BagReader(self.path, warn=self.warn) as bag:
                pubs = self._publishers(node, bag)
                if not pubs:
                    raise DataError(f"{self.path}: no topic can be played")
                clock_pub = node.create_publisher(Clock, "/clock", 10) if self.clock else None
                self._wait_for_subscribers(pubs)
                while True:
                    self._play_once(bag, pubs, clock_pub, Clock)
                    self.report.loops += 1
                    if not self.loop:
                        break
                self._finish_line()
                # Reliable messages still in flight are delivered before the publishers go away.
                time.sleep(0.5)
        finally:
            self.report.wall_s = time.monotonic() - t_start
            node.destroy_node()
            if own_init:
                rclpy.try_shutdown()
        return self.report

    def _play_once(self, bag: BagReader, pubs: dict[str, Any], clock_pub: Any, clock_cls: type) -> None:
        from builtin_interfaces.msg import Time

        topics = list(pubs)
        wall0 = time.monotonic()
        bag0: int | None = None
        last_clock = -1.0
        last_line = 0.0
        total = sum((bag.topics[t].count or 0) for t in topics) or None
        n = 0
        for raw in bag.raw_messages(topics=topics):
            if bag0 is None:
                bag0 = raw.timestamp
            dt_bag = (raw.timestamp - bag0) / NS_PER_S
            if self.rate > 0:
                delay = wall0 + dt_bag / self.rate - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            now = time.monotonic()
            if clock_pub is not None and now - last_clock >= _CLOCK_PERIOD:
                sec, nsec = divmod(raw.timestamp, NS_PER_S)
                clock_pub.publish(clock_cls(clock=Time(sec=sec, nanosec=nsec)))
                last_clock = now
            pubs[raw.topic].publish(bytes(raw.data))
            self.report.published[raw.topic] = self.report.published.get(raw.topic, 0) + 1
            n += 1
            self.report.bag_s = max(self.report.bag_s, dt_bag)
            if self.progress is not None and now - last_line >= 0.25:
                last_line = now
                self._line(dt_bag, n, total)
        if self.progress is not None and n:
            self._line(self.report.bag_s, n, total)

    def _line(self, t: float, n: int, total: int | None) -> None:
        assert self.progress is not None
        pct = f" ({100 * n / total:3.0f}%)" if total else ""
        loop = f" loop {self.report.loops + 1}" if self.loop else ""
        text = f"[play] t={t:7.2f} s  {n} msgs{pct}  rate {self.rate:g}{loop}"
        if self._progress_is_tty():
            self.progress.write(f"\r{text}   ")
        else:
            # A log file gets a plain line every few seconds, not hundreds of carriage returns on one line.
            now = time.monotonic()
            if now - self._last_plain < _PLAIN_PERIOD and (total is None or n < total):
                return
            self._last_plain = now
            self.progress.write(text + "\n")
        self.progress.flush()

    def _progress_is_tty(self) -> bool:
        isatty = getattr(self.progress, "isatty", None)
        return bool(isatty and isatty())

    def _finish_line(self) -> None:
        if self.progress is not None and self._progress_is_tty():
            self.progress.write("\n")
            self.progress.flush()
