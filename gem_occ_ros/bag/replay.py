"""Offline replay: a bag (or a HIOcc sequence, as messages in memory) through the node's own pipeline.

Every message goes through ``MappingPipeline.on_*`` exactly as the node's subscription callbacks call it
(``realtime=False``: back-pressure instead of drops, message-time timeouts), so a replay integrates what the
node would, deterministically. No DDS is involved.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from gem_occ_ros.bag.frames import CameraTopics, MessageFactory, StampedMessage, TopicTemplates
from gem_occ_ros.bag.outputs import OutputRecorder
from gem_occ_ros.bag.reader import BagReader
from gem_occ_ros.bag.typestore import jazzy_typestore
from gem_occ_ros.config import MapperConfig
from gem_occ_ros.errors import DataError
from gem_occ_ros.pipeline import MappingPipeline
from gem_occ_ros.sync import INPUT_ORDER
from gem_occ_ros.types import Observation, ObservationGroup
from gem_occ_ros.units import NS_PER_S

__all__ = ["ReplayReport", "Replayer", "routes_for"]

Route = tuple[str, str]  # (camera, stream); camera "" for /tf ("tf") and /tf_static ("tf_static")


def routes_for(
    cameras: Iterable[str],
    templates: TopicTemplates | None = None,
    *,
    tf_topic: str = "/tf",
    tf_static_topic: str = "/tf_static",
) -> dict[str, Route]:
    """Topic -> (camera, stream) for the node's inputs of ``cameras`` (plus the TF topics)."""
    routes: dict[str, Route] = {tf_topic: ("", "tf"), tf_static_topic: ("", "tf_static")}
    for cam in cameras:
        names = CameraTopics.for_camera(cam, templates)
        for stream in INPUT_ORDER:
            routes[getattr(names, stream)] = (cam, stream)
    return routes


@dataclass
class ReplayReport:
    """What a replay did (the body of ``summary.json``).

    Attributes:
        input: The bag or sequence replayed.
        kind: ``rosbag2`` or ``hiocc``.
        frames: Frames (observations or pano groups) integrated into the map.
        frames_synced: Frames the synchronizer completed.
        dropped: Frames dropped (by reason in ``drops``).
        messages: Messages fed to the pipeline.
        skipped: Bag messages not readable, by topic.
        wall_s: Wall time of the replay (reading, conversion, integration).
        hz: Frames integrated per second of wall time.
        integrate_hz: Frames per second of integration alone (mean latency).
        input_hz: Frames per second of message time (the recorded rate).
        gaussians: Gaussians in the final map.
        mb: Map memory (MB).
        error: Why the input ended early (the map holds what came before), or None.
        metrics: Scores against ground truth, when given: the "map knows" IoU / mIoU against the solid scene
            voxels at the top level, ``surface`` (:func:`gem_occ_ros.eval.evaluate.evaluate_map` against the
            surface target) and ``online`` (progress AUC, revisit consistency).
        map: The map file written.
        outputs: The MCAP of the map outputs written, if any.
    """

    input: str
    kind: str
    frames: int = 0
    frames_synced: int = 0
    dropped: int = 0
    drops: dict[str, int] = field(default_factory=dict)
    messages: int = 0
    skipped: dict[str, int] = field(default_factory=dict)
    wall_s: float = 0.0
    hz: float = 0.0
    integrate_hz: float = 0.0
    input_hz: float = 0.0
    gaussians: int = 0
    mb: float = 0.0
    error: str | None = None
    metrics: dict[str, Any] | None = None
    map: str | None = None
    outputs: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return asdict(self)


class Replayer:
    """Feeds messages to a ``MappingPipeline`` in offline mode.

    Args:
        config: The configuration (cameras, pose_source, node section ... as the node reads it).
        templates: Topic naming (default: the node's defaults).
        progress: Show a tqdm progress bar (stderr).
        warn: Receives warnings of the reader and the pipeline (default: logging).
        pipeline: An existing pipeline (default: a new one with ``realtime=False``).
        tf_topic: Topic of the dynamic transforms.
        tf_static_topic: Topic of the static transforms.
        outputs: Receives the message time of every message fed and the end of the input (writes the map
            outputs at the publish rate).
    """

    def __init__(
        self,
        config: MapperConfig,
        *,
        templates: TopicTemplates | None = None,
        progress: bool = True,
        warn: Callable[[str], None] | None = None,
        pipeline: MappingPipeline | None = None,
        tf_topic: str = "/tf",
        tf_static_topic: str = "/tf_static",
        outputs: OutputRecorder | None = None,
    ) -> None:
        self.config = config
        self.templates = templates or TopicTemplates()
        self.progress = progress
        self.warn = warn
        self.pipeline = pipeline or MappingPipeline(config, realtime=False, on_warning=warn)
        self.routes = routes_for(config.cameras, self.templates, tf_topic=tf_topic, tf_static_topic=tf_static_topic)
        self.outputs = outputs
        self._clock_topic = CameraTopics.for_camera(config.cameras[0], self.templates).image
        self._stamps: list[int] = []
        self.messages = 0
        self.on_step: Callable[[int], None] | None = None
        """Called with a time step's index once its messages were fed and every complete frame integrated
        (the online evaluation queries the map there)."""

    # ---------------------------------------------------------------- feeding
    def feed(self, topic: str, msg: Any, timestamp: int = 0) -> bool:
        """Hand one message to the pipeline as the node's callback for ``topic`` would; False if not an input."""
        route = self.routes.get(topic)
        if route is None:
            return False
        camera, stream = route
        if stream == "tf":
            self.pipeline.on_tf(msg, static=False)
        elif stream == "tf_static":
            self.pipeline.on_tf(msg, static=True)
        else:
            self.pipeline.on_stream(camera, stream, msg)
            if topic == self._clock_topic:
                self._stamps.append(timestamp)
        self.messages += 1
        if self.outputs is not None:
            self.outputs.tick(timestamp)
        return True

    def _bar(self, total: int | None, desc: str) -> Any:
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, unit="frame", disable=not self.progress, leave=False, dynamic_ncols=True)

    # ---------------------------------------------------------------- inputs
    def run_bag(self, path: str | Path) -> ReplayReport:
        """Replay every input topic of a rosbag2 (mcap or sqlite3, file or folder, split, without metadata).

        A damaged bag ends the replay early: the report's ``error`` says why, the map keeps what was read.
        """
        report = ReplayReport(input=str(path), kind="rosbag2")
        t0 = time.perf_counter()
        with BagReader(path, warn=self.warn) as bag:
            wanted = [t for t in self.routes if t in bag.topics]
            images = [t for t, (_c, s) in self.routes.items() if s == "image" and t in bag.topics]
            if not images:
                have = ", ".join(sorted(bag.topics)) or "none"
                want = ", ".join(sorted(t for t, (_c, s) in self.routes.items() if s == "image"))
                raise DataError(f"{path}: no image topic of the configured cameras ({want}); the bag has: {have}")
            first = bag.topics.get(self._clock_topic)
            steps = 0
            with self._bar(first.count if first else None, "replay") as bar:
                try:
                    for raw, msg in bag.messages(topics=wanted):
                        if raw.topic == self._clock_topic and steps and self.on_step is not None:
                            # The previous step's messages are all in: integrate what is complete.
                            while self.pipeline.process_next(0.0):
                                pass
                            self.on_step(steps - 1)
                        self.feed(raw.topic, msg, raw.timestamp)
                        if raw.topic == self._clock_topic:
                            steps += 1
                            bar.update(1)
                except DataError as exc:
                    report.error = str(exc)
            report.skipped = dict(bag.skipped)
        report = self._finish(report, t0)
        if steps and self.on_step is not None:
            self.on_step(steps - 1)
        return report

    def run_steps(self, steps: Iterable[Observation | ObservationGroup], *, total: int | None = None) -> ReplayReport:
        """Replay observations (e.g. of a HIOcc sequence) by turning each into the node's input messages."""
        report = ReplayReport(input="<observations>", kind="hiocc")
        t0 = time.perf_counter()
        factory = MessageFactory(jazzy_typestore(), templates=self.templates, map_frame=self.config.map_frame)
        with self._bar(total, "replay") as bar:
            for index, step in enumerate(steps):
                for m in factory.group_messages(step):
                    self._feed_stamped(m)
                if self.on_step is not None:
                    self.pipeline.drain()
                    self.on_step(index)
                bar.update(1)
        return self._finish(report, t0)

    def _feed_stamped(self, m: StampedMessage) -> None:
        self.feed(m.topic, m.msg, m.timestamp)

    def _finish(self, report: ReplayReport, t0: float) -> ReplayReport:
        self.pipeline.drain()
        if self.outputs is not None:
            self.outputs.final()
        report.wall_s = time.perf_counter() - t0
        st = self.pipeline.stats()
        report.frames = st.integrated
        report.frames_synced = st.frames_synced
        report.dropped = st.dropped
        report.drops = dict(st.drops)
        report.messages = self.messages
        report.hz = st.integrated / report.wall_s if report.wall_s > 0 else 0.0
        report.integrate_hz = 1.0 / st.latency_mean if st.latency_mean > 0 else 0.0
        if len(self._stamps) > 1:
            span = (max(self._stamps) - min(self._stamps)) / NS_PER_S
            report.input_hz = (len(self._stamps) - 1) / span if span > 0 else 0.0
        report.gaussians = st.num_gaussians
        report.mb = st.memory_mb
        return report


def format_report(report: ReplayReport, extra: Mapping[str, Any] | None = None) -> str:
    """A short human summary line."""
    parts = [
        f"{report.frames} frames",
        f"{report.hz:.1f} Hz",
        f"{report.gaussians} Gaussians",
        f"{report.mb:.1f} MB",
    ]
    if report.dropped:
        parts.append(f"{report.dropped} dropped")
    if report.metrics:
        surface = report.metrics.get("surface", {}).get("all_observed")
        if surface:
            parts.append(f"IoU {_num(surface.get('iou'))} (all the depth saw)")
            parts.append(f"mIoU {_num(surface.get('miou'))}")
        parts.append(f"map-known IoU {_num(report.metrics.get('iou'))}")
        online = report.metrics.get("online")
        if online:
            parts.append(f"progress AUC {_num(online.get('progress_auc'))}")
            parts.append(f"revisit consistency {_num(online.get('revisit_consistency'))}")
    for k, v in (extra or {}).items():
        parts.append(f"{k} {v}")
    return ", ".join(parts)


def _num(v: Any) -> str:
    return "n/a" if v is None or v != v else f"{float(v):.3f}"
