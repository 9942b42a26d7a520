"""Write rosbag2 bags (mcap or sqlite3, metadata.yaml included) from rosbags messages."""

from __future__ import annotations

import shutil
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

from rosbags.interfaces import Connection, Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.typesys.store import Typestore

from gem_occ_ros.bag.typestore import jazzy_typestore, typestore_with
from gem_occ_ros.errors import DataError

__all__ = ["STORAGES", "BagWriter", "qos_profile"]

STORAGES: dict[str, StoragePlugin] = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
_INFINITE = QosTime(sec=9223372036, nsec=854775807)  # what rosbag2 records for "no deadline / lifespan"


def qos_profile(*, reliable: bool = True, transient_local: bool = False, depth: int = 10) -> Qos:
    """An offered QoS profile as rosbag2 records it (``ros2 bag play`` offers it again on replay)."""
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=depth,
        reliability=QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
        durability=QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
        deadline=_INFINITE,
        lifespan=_INFINITE,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=_INFINITE,
        avoid_ros_namespace_conventions=False,
    )


class BagWriter:
    """A new rosbag2 bag folder, used as a context manager; topics are added on first write.

    Args:
        path: Bag folder to create (must not exist).
        storage: ``mcap`` or ``sqlite3``.
        custom_types: ``{pkg/msg/Name: .msg text}`` of types beyond ROS 2 Jazzy (e.g. gem_occ_interfaces);
            their definitions are stored in the bag like any other.
        typestore: Typestore to serialize with (default: Jazzy plus ``custom_types``).
        single_file: Write one storage file at ``path`` (e.g. ``outputs.mcap``, what Foxglove opens) instead of a
            bag folder: the folder is written beside it and its storage file moved to ``path`` on close (MCAP keeps
            the types and QoS inside the file; metadata.yaml is dropped).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        storage: Literal["mcap", "sqlite3"] = "mcap",
        custom_types: Mapping[str, str] | None = None,
        typestore: Typestore | None = None,
        single_file: bool = False,
    ) -> None:
        if storage not in STORAGES:
            raise DataError(f"storage: {storage!r} is not one of {', '.join(STORAGES)}")
        self.path = Path(path)
        self._folder = self.path.with_name(f"{self.path.name}.partial") if single_file else self.path
        for p in {self.path, self._folder}:
            if p.exists():
                raise DataError(f"{p}: exists already; a bag is never overwritten")
        store = typestore if typestore is not None else jazzy_typestore()
        if custom_types:
            store = typestore_with(custom_types, base=store)
        self.typestore: Typestore = store
        self.storage = storage
        self._writer = Writer(self._folder, version=9, storage_plugin=STORAGES[storage])
        self._connections: dict[str, Connection] = {}
        self.counts: dict[str, int] = {}

    def __enter__(self) -> BagWriter:
        try:
            self._writer.open()
        except WriterError as exc:
            raise DataError(f"{self.path}: cannot create the bag ({exc})") from exc
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self._writer.close()
        if self._folder != self.path:
            (stored,) = (f for f in self._folder.iterdir() if f.suffix in (".mcap", ".db3"))
            stored.replace(self.path)
            shutil.rmtree(self._folder)

    def add_topic(self, topic: str, msgtype: str, *, qos: Qos | None = None) -> None:
        """Declare a topic with its type and the QoS a player should offer (default reliable, volatile)."""
        if topic in self._connections:
            if self._connections[topic].msgtype != msgtype:
                raise DataError(f"{topic}: already added with type {self._connections[topic].msgtype}")
            return
        if msgtype not in self.typestore.types:
            raise DataError(f"{msgtype}: unknown message type (pass its .msg text in custom_types)")
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, typestore=self.typestore, offered_qos_profiles=[qos or qos_profile()]
        )
        self.counts[topic] = 0

    def write(self, topic: str, timestamp: int, msg: Any, *, msgtype: str | None = None) -> None:
        """Serialize ``msg`` (a rosbags message of this typestore) and store it at ``timestamp`` ns."""
        msgtype = msgtype or msg.__msgtype__
        if topic not in self._connections:
            self.add_topic(topic, msgtype)
        self.write_raw(topic, timestamp, self.typestore.serialize_cdr(msg, msgtype))

    def write_raw(self, topic: str, timestamp: int, data: bytes | memoryview) -> None:
        """Store already serialized CDR bytes on a topic added before."""
        self._writer.write(self._connections[topic], int(timestamp), data)
        self.counts[topic] += 1
