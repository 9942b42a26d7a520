"""Fallback for damaged .db3 files: scan the messages table row by row with the standard sqlite3 module."""

from __future__ import annotations

import sqlite3
from collections.abc import Collection, Iterator
from pathlib import Path

from gem_occ_ros.bag.records import BagMessage, TopicInfo
from gem_occ_ros.bag.typestore import normalize_msgtype
from gem_occ_ros.errors import DataError

__all__ = ["SqliteScanFile"]


class SqliteScanFile:
    """A rosbag2 sqlite3 file whose index or statistics cannot be read: rows come in storage (rowid) order."""

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            self.db = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro&immutable=1", uri=True)
            rows = self.db.execute("SELECT id, name, type, serialization_format FROM topics").fetchall()
        except sqlite3.Error as exc:
            raise DataError(f"{path}: not a readable rosbag2 sqlite3 file ({exc})") from exc
        self.names = {int(i): (str(n), normalize_msgtype(str(t))) for i, n, t, _f in rows}
        self.topics: list[TopicInfo] = [
            TopicInfo(name=str(n), msgtype=normalize_msgtype(str(t)), count=None, serialization_format=str(f))
            for _i, n, t, f in rows
        ]

    def messages(self, topics: Collection[str] | None) -> Iterator[BagMessage]:
        """Rows until the first unreadable page; then DataError."""
        n = 0
        try:
            for topic_id, timestamp, data in self.db.execute("SELECT topic_id, timestamp, data FROM messages"):
                name, msgtype = self.names.get(int(topic_id), ("", ""))
                n += 1
                if name and (topics is None or name in topics):
                    yield BagMessage(name, msgtype, int(timestamp), data)
        except sqlite3.Error as exc:
            raise DataError(f"{self.path}: damaged after {n} row(s) ({exc})") from exc

    def close(self) -> None:
        """Close the database."""
        self.db.close()
