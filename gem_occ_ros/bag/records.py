"""The records every bag backend yields: one topic of a bag and one serialized message.

They sit below the reader and its fallback backends (``_mcap_stream``, ``_sqlite_scan``), which all build them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["BagMessage", "TopicInfo"]


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag.

    Attributes:
        name: Topic name.
        msgtype: Message type, normalized to ``pkg/msg/Name``.
        count: Messages stored (from the bag's index; None when the file gives no count).
        serialization_format: ``cdr`` for ROS 2; other formats are skipped.
        definition: Message definition the bag carries ('' when none), in ``definition_format`` (msg or idl).
        offered_qos: rosbags ``Qos`` profiles the recorder saw (may be empty).
    """

    name: str
    msgtype: str
    count: int | None
    serialization_format: str = "cdr"
    definition: str = ""
    definition_format: str = ""
    offered_qos: tuple[Any, ...] = ()


@dataclass(frozen=True)
class BagMessage:
    """One serialized message: topic, type, receive timestamp (ns) and CDR bytes."""

    topic: str
    msgtype: str
    timestamp: int
    data: bytes | memoryview
