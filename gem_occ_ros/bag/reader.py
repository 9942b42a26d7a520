"""Read rosbag2 bags robustly: mcap and sqlite3, file or folder, split, with or without metadata.yaml.

``BagReader`` yields messages of all files of a bag in timestamp order. It never crashes on what real bags
contain: topics of unknown types or of a serialization other than CDR are skipped with one message each, a
message that does not deserialize is skipped with a message, and a damaged file (truncated recording, corrupt
chunk or page) ends the stream with a ``DataError`` after every message read before it was yielded. An MCAP
file without a valid summary (a recording that was killed) is read record by record; a sqlite3 file that the
rosbags reader refuses is scanned row by row.
"""

from __future__ import annotations

import heapq
import logging
import re
from collections import Counter
from collections.abc import Callable, Collection, Iterator
from contextlib import ExitStack, suppress
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import yaml
from rosbags.interfaces import MessageDefinitionFormat
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.rosbag2 import ReaderError

from gem_occ_ros.bag._mcap_stream import McapStreamFile
from gem_occ_ros.bag._sqlite_scan import SqliteScanFile
from gem_occ_ros.bag.records import BagMessage, TopicInfo
from gem_occ_ros.bag.typestore import BagTypes, normalize_msgtype, parse_definition
from gem_occ_ros.errors import DataError

__all__ = ["STORAGE_SUFFIXES", "BagMessage", "BagReader", "TopicInfo", "find_bag_files"]

STORAGE_SUFFIXES = {".mcap": "mcap", ".db3": "sqlite3"}
_LOG = logging.getLogger("gem_occ_ros.bag")


def _natural_key(path: Path) -> tuple[Any, ...]:
    return tuple(int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.name))


def find_bag_files(folder: Path) -> list[Path]:
    """Storage files of a folder without metadata.yaml, in split order (``x_0``, ``x_1``, ..., ``x_10``)."""
    return sorted((p for p in folder.iterdir() if p.suffix in STORAGE_SUFFIXES and p.is_file()), key=_natural_key)


class _RosbagsFile:
    """One storage file (or a compressed rosbag2 folder) through rosbags."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.reader = RosbagsReader(path)
        self.reader.open()
        self.topics: list[TopicInfo] = []
        for c in self.reader.connections:
            fmt = {MessageDefinitionFormat.MSG: "msg", MessageDefinitionFormat.IDL: "idl"}.get(c.msgdef.format, "")
            self.topics.append(
                TopicInfo(
                    name=c.topic,
                    msgtype=normalize_msgtype(c.msgtype),
                    count=c.msgcount,
                    serialization_format=getattr(c.ext, "serialization_format", "cdr"),
                    definition=c.msgdef.data if fmt else "",
                    definition_format=fmt,
                    offered_qos=tuple(getattr(c.ext, "offered_qos_profiles", ()) or ()),
                )
            )

    def messages(self, topics: Collection[str] | None) -> Iterator[BagMessage]:
        conns = [c for c in self.reader.connections if topics is None or c.topic in topics]
        if not conns:
            return
        for c, ts, data in self.reader.messages(conns):
            yield BagMessage(c.topic, normalize_msgtype(c.msgtype), ts, data)

    def close(self) -> None:
        self.reader.close()


_Source = _RosbagsFile | McapStreamFile | SqliteScanFile


def _open_file(path: Path, warn: Callable[[str], None]) -> _Source:
    try:
        return _RosbagsFile(path)
    except Exception as exc:  # ReaderError, OSError, and sqlite (apsw) errors, which derive from Exception only
        if path.suffix == ".mcap":
            warn(f"{path}: {exc} - reading it record by record (truncated or unindexed recording?)")
            return McapStreamFile(path)
        if path.suffix == ".db3":
            warn(f"{path}: {exc} - scanning its rows in storage order")
            return SqliteScanFile(path)
        raise DataError(f"{path}: cannot open ({type(exc).__name__}: {exc})") from exc


def _read_metadata(folder: Path) -> dict[str, Any]:
    path = folder / "metadata.yaml"
    try:
        doc = yaml.safe_load(path.read_text())
        info = doc["rosbag2_bagfile_information"]
        if not isinstance(info, dict):
            raise TypeError("rosbag2_bagfile_information is not a mapping")
        return info
    except (OSError, yaml.YAMLError, KeyError, TypeError) as exc:
        raise DataError(f"{path}: not a rosbag2 metadata file ({type(exc).__name__}: {exc})") from exc


def _default_warn(message: str) -> None:
    _LOG.warning(message)


@dataclass
class _Plan:
    files: list[Path] = field(default_factory=list)
    whole_folder: Path | None = None  # compressed bags go through rosbags' directory reader
    formats: dict[str, str] = field(default_factory=dict)  # topic -> serialization format from metadata.yaml


class BagReader:
    """A rosbag2 bag, opened as a context manager.

    Args:
        path: A bag folder (with or without metadata.yaml) or one ``.mcap`` / ``.db3`` file.
        warn: Receives one-line messages about skipped topics or messages (default: the ``gem_occ_ros.bag``
            logger).

    Raises:
        DataError: the path is missing, not a rosbag2, or no storage file opens.
    """

    def __init__(self, path: str | Path, *, warn: Callable[[str], None] | None = None) -> None:
        self.path = Path(path)
        self.warn = warn or _default_warn
        self.topics: dict[str, TopicInfo] = {}
        self.types: BagTypes | None = None
        self.skipped: Counter[str] = Counter()
        self.read_count = 0
        self.storage = ""
        self._files: list[_Source] = []
        self._stack: ExitStack | None = None
        self._warned: set[str] = set()

    def _plan(self) -> _Plan:
        p = self.path
        if not p.exists():
            raise DataError(f"{p}: no such bag")
        if p.is_file():
            if p.suffix == ".bag":
                raise DataError(f"{p}: a ROS 1 bag; convert it first (e.g. rosbags-convert --src {p.name})")
            if p.suffix not in STORAGE_SUFFIXES:
                raise DataError(f"{p}: not a rosbag2 file (expected .mcap, .db3 or a bag folder)")
            return _Plan(files=[p])
        if not (p / "metadata.yaml").is_file():
            files = find_bag_files(p)
            if not files:
                raise DataError(f"{p}: no metadata.yaml and no .mcap or .db3 file in the folder")
            self.warn(f"{p}: no metadata.yaml; reading {len(files)} storage file(s) directly")
            return _Plan(files=files)
        meta = _read_metadata(p)
        formats = {}
        for t in meta.get("topics_with_message_count") or []:
            tm = (t or {}).get("topic_metadata") or {}
            if "name" in tm and "serialization_format" in tm:
                formats[str(tm["name"])] = str(tm["serialization_format"])
        if str(meta.get("compression_mode") or "").lower() not in ("", "none"):
            return _Plan(whole_folder=p, formats=formats)
        names = [Path(str(x)).name for x in meta.get("relative_file_paths") or []]
        files = [p / n for n in names if (p / n).is_file()]
        if missing := [n for n in names if not (p / n).is_file()]:
            self.warn(f"{p}: metadata.yaml lists missing file(s) {', '.join(missing)}; reading the others")
        if not files:
            files = find_bag_files(p)
            if not files:
                raise DataError(f"{p}: metadata.yaml lists no storage file that exists")
        return _Plan(files=files, formats=formats)

    def open(self) -> BagReader:
        """Open every storage file and build the typestore (Jazzy + the bag's own definitions)."""
        if self._stack is not None:
            raise DataError(f"{self.path}: already open")
        plan = self._plan()
        self._stack = ExitStack()
        try:
            if plan.whole_folder is not None:
                try:
                    self._files.append(_RosbagsFile(plan.whole_folder))
                except (ReaderError, OSError) as exc:
                    raise DataError(f"{plan.whole_folder}: cannot open ({exc})") from exc
            else:
                for f in plan.files:
                    self._files.append(_open_file(f, self.warn))
            for src in self._files:
                self._stack.callback(src.close)
            suffixes = {f.suffix for f in plan.files} or {".mcap"}
            self.storage = "+".join(sorted(STORAGE_SUFFIXES.get(s, s) for s in suffixes))
            self._collect_topics(plan.formats)
        except BaseException:
            self.close()
            raise
        return self

    def _collect_topics(self, formats: dict[str, str]) -> None:
        definitions: dict[str, dict[str, Any]] = {}
        for src in self._files:
            for t in src.topics:
                fmt = formats.get(t.name, t.serialization_format)
                old = self.topics.get(t.name)
                if old is None:
                    self.topics[t.name] = TopicInfo(
                        t.name, t.msgtype, t.count, fmt, t.definition, t.definition_format, t.offered_qos
                    )
                else:
                    count = None if old.count is None or t.count is None else old.count + t.count
                    self.topics[t.name] = TopicInfo(
                        t.name,
                        old.msgtype,
                        count,
                        old.serialization_format,
                        old.definition or t.definition,
                        old.definition_format or t.definition_format,
                        old.offered_qos or t.offered_qos,
                    )
                    if old.msgtype != t.msgtype:
                        self.warn(f"{t.name}: type {t.msgtype} in one file and {old.msgtype} in another")
                if t.definition_format and t.msgtype not in definitions:
                    # A service event stored with the .srv text does not parse: the Jazzy type (if any) is used.
                    with suppress(DataError):
                        definitions[t.msgtype] = parse_definition(
                            t.msgtype, t.definition, idl=t.definition_format == "idl"
                        )
        try:
            self.types = BagTypes(definitions)
        except Exception as exc:  # inconsistent definitions inside the bag: use Jazzy alone
            self.warn(f"{self.path}: the bag's message definitions conflict ({exc}); using the Jazzy types")
            self.types = BagTypes()

    def close(self) -> None:
        """Close every storage file (idempotent)."""
        stack, self._stack = self._stack, None
        self._files = []
        if stack is not None:
            stack.close()

    def __enter__(self) -> BagReader:
        return self.open()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    @property
    def message_count(self) -> int | None:
        """Messages in the bag's index (None when a file was read without one)."""
        counts = [t.count for t in self.topics.values()]
        return None if any(c is None for c in counts) else sum(c for c in counts if c is not None)

    def _skip_once(self, topic: str, reason: str) -> None:
        if topic not in self._warned:
            self._warned.add(topic)
            self.warn(f"skipping topic {topic}: {reason}")

    def raw_messages(self, *, topics: Collection[str] | None = None) -> Iterator[BagMessage]:
        """Serialized messages of all files in timestamp order (optionally only ``topics``).

        Raises:
            DataError: after the last readable message, when a file is damaged.
        """
        if self._stack is None:
            raise DataError(f"{self.path}: bag is not open")
        wanted = set(topics) if topics is not None else None
        streams = [self._guarded(src, wanted) for src in self._files]
        for msg in heapq.merge(*streams, key=lambda m: m.timestamp) if len(streams) > 1 else streams[0]:
            self.read_count += 1
            yield msg

    def _guarded(self, src: _Source, topics: Collection[str] | None) -> Iterator[BagMessage]:
        n = 0
        try:
            for msg in src.messages(topics):
                n += 1
                yield msg
        except DataError:
            raise
        except Exception as exc:  # any failure of the storage layer on damaged data
            raise DataError(
                f"{src.path}: damaged after {n} message(s) of this file ({type(exc).__name__}: {exc})"
            ) from exc

    def deserialize(self, msg: BagMessage) -> Any | None:
        """The rosbags message, or None (with one message per topic) when it cannot be deserialized."""
        info = self.topics.get(msg.topic)
        fmt = info.serialization_format if info else "cdr"
        if fmt != "cdr":
            self.skipped[msg.topic] += 1
            self._skip_once(msg.topic, f"serialization format {fmt!r} is not CDR")
            return None
        assert self.types is not None
        if msg.msgtype not in self.types:
            self.skipped[msg.topic] += 1
            self._skip_once(msg.topic, f"unknown message type {msg.msgtype}")
            return None
        try:
            return self.types.deserialize(msg.data, msg.msgtype)
        except Exception as exc:  # rosbags raises SerdeError, struct.error, IndexError ... on bad bytes
            self.skipped[msg.topic] += 1
            if self.skipped[msg.topic] == 1:
                self.warn(
                    f"{msg.topic}: a {msg.msgtype} at t={msg.timestamp} does not deserialize ({exc}); skipped "
                    "(further failures on this topic are only counted)"
                )
            return None

    def messages(self, *, topics: Collection[str] | None = None) -> Iterator[tuple[BagMessage, Any]]:
        """(raw, deserialized) pairs in timestamp order; undecodable messages are skipped (see ``skipped``)."""
        for raw in self.raw_messages(topics=topics):
            obj = self.deserialize(raw)
            if obj is not None:
                yield raw, obj
