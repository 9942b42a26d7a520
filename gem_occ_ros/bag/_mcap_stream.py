"""Fallback for MCAP files whose summary or footer is damaged: read record by record from the start.

No record may declare more bytes than the whole file holds: a damaged or crafted length field ends the
readable data (a DataError after the messages before it) instead of allocating what it claims.
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Collection, Iterator
from pathlib import Path

from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader

from gem_occ_ros.bag.records import BagMessage, TopicInfo
from gem_occ_ros.bag.typestore import normalize_msgtype
from gem_occ_ros.errors import DataError

__all__ = ["McapStreamFile"]

_DEF_FORMATS = {"ros2msg": "msg", "ros2idl": "idl"}


class McapStreamFile:
    """An MCAP file read without its index. A first pass finds the channels and where the readable data ends."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        counts: Counter[int] = Counter()
        self.error: str | None = None
        try:
            for rec in self._records():
                if isinstance(rec, Message):
                    counts[rec.channel_id] += 1
        except Exception as exc:  # McapError, struct.error, ValueError, MemoryError (a chunk's declared size) ...
            self.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        self.total = sum(counts.values())
        self.topics: list[TopicInfo] = []
        for cid, ch in self.channels.items():
            schema = self.schemas.get(ch.schema_id)
            fmt = _DEF_FORMATS.get(schema.encoding, "") if schema else ""
            self.topics.append(
                TopicInfo(
                    name=ch.topic,
                    msgtype=normalize_msgtype(schema.name) if schema else "",
                    count=counts[cid],
                    serialization_format=ch.message_encoding or "cdr",
                    definition=schema.data.decode("utf-8", "replace") if fmt and schema else "",
                    definition_format=fmt,
                )
            )

    def _records(self) -> Iterator[object]:
        with self.path.open("rb") as f:
            size = os.fstat(f.fileno()).st_size
            for rec in StreamReader(f, validate_crcs=True, record_size_limit=size).records:
                if isinstance(rec, Schema):
                    self.schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    self.channels[rec.id] = rec
                yield rec

    def messages(self, topics: Collection[str] | None) -> Iterator[BagMessage]:
        """Messages in file order; after the last complete record, DataError if the file is damaged."""
        n = 0
        try:
            for rec in self._records():
                if isinstance(rec, Message) and n < self.total:
                    ch = self.channels.get(rec.channel_id)
                    if ch is None:
                        continue
                    n += 1
                    if topics is None or ch.topic in topics:
                        schema = self.schemas.get(ch.schema_id)
                        msgtype = normalize_msgtype(schema.name) if schema else ""
                        yield BagMessage(ch.topic, msgtype, rec.log_time, rec.data)
        except Exception:  # the same failures as the first pass
            pass  # reported below, with the count of the first pass
        if self.error is not None:
            raise DataError(f"{self.path}: truncated or damaged after {self.total} message(s) ({self.error})")

    def close(self) -> None:
        """Nothing is held open between passes."""
