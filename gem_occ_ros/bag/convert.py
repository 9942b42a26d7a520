"""Observation sequences (e.g. a HIOcc sequence) -> a rosbag2 with the topics of ``gem_occ_node``."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from rosbags.interfaces import Qos

from gem_occ_ros.bag.frames import MessageFactory, TopicTemplates
from gem_occ_ros.bag.writer import BagWriter, qos_profile
from gem_occ_ros.types import Observation, ObservationGroup

__all__ = ["BagSummary", "write_observations"]

Step = Observation | ObservationGroup | Sequence[Observation]


@dataclass
class BagSummary:
    """What was written: path, storage, frames (time steps), messages per topic, bytes on disk."""

    path: Path
    storage: str
    frames: int = 0
    counts: dict[str, int] = field(default_factory=dict)
    bytes: int = 0


def _qos_for(topic: str) -> Qos:  # sensors offered reliable so that a reliable or best-effort subscriber both match
    return qos_profile(transient_local=topic == "/tf_static", depth=1 if topic == "/tf_static" else 10)


def write_observations(
    steps: Iterable[Step],
    out: str | Path,
    *,
    storage: Literal["mcap", "sqlite3"] = "mcap",
    depth_encoding: str = "32FC1",
    templates: TopicTemplates | None = None,
    map_frame: str = "map",
    tf: bool = True,
    on_step: Callable[[int], None] | None = None,
) -> BagSummary:
    """Write one time step after another (an Observation or a pano group) as the node's input messages.

    Args:
        steps: Observations or ObservationGroups in time order.
        out: Bag folder to create.
        storage: ``mcap`` or ``sqlite3``.
        depth_encoding: ``32FC1`` metres or ``16UC1`` millimetres.
        templates: Topic / frame naming (default: the node's defaults).
        map_frame: Frame of the poses.
        tf: Also write ``/tf`` and ``/tf_static``.
        on_step: Called with the number of steps written so far (progress).

    Raises:
        DataError: the bag exists, a frame is malformed, or a pano rig is not rigid.
    """
    summary = BagSummary(Path(out), storage)
    with BagWriter(out, storage=storage) as bag:
        factory = MessageFactory(
            bag.typestore, templates=templates, map_frame=map_frame, depth_encoding=depth_encoding, tf=tf
        )
        for step in steps:
            for m in factory.group_messages(step):
                if m.topic not in bag.counts:
                    bag.add_topic(m.topic, m.msgtype, qos=_qos_for(m.topic))
                bag.write(m.topic, m.timestamp, m.msg, msgtype=m.msgtype)
            summary.frames += 1
            if on_step is not None:
                on_step(summary.frames)
        summary.counts = dict(bag.counts)
    summary.bytes = sum(f.stat().st_size for f in summary.path.iterdir() if f.is_file())
    return summary
