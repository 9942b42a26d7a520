"""Message types for bags: the ROS 2 Jazzy typestore plus types defined by .msg text or by a bag itself."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from rosbags.typesys import Stores, TypesysError, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from gem_occ_ros.errors import DataError

__all__ = [
    "BagTypes",
    "jazzy_typestore",
    "normalize_msgtype",
    "parse_definition",
    "types_from_msg_dir",
    "typestore_with",
]

_IDL_SEP = "=" * 80 + "\n"


def normalize_msgtype(name: str) -> str:
    """``pkg/Name`` (legacy, no interface kind) -> ``pkg/msg/Name``; anything else unchanged."""
    parts = name.split("/")
    if len(parts) == 2 and all(parts):
        return f"{parts[0]}/msg/{parts[1]}"
    return name


def jazzy_typestore() -> Typestore:
    """A fresh typestore with every ROS 2 Jazzy message type rosbags ships."""
    return get_typestore(Stores.ROS2_JAZZY)


def parse_definition(msgtype: str, text: str, *, idl: bool = False) -> dict[str, Any]:
    """Parse a message definition (``.msg`` text with ``MSG:`` sections, or IDL) into rosbags type trees.

    Raises:
        DataError: the text does not parse or does not define ``msgtype``.
    """
    try:
        if not idl:
            typs = dict(get_types_from_msg(text, msgtype))
        elif text.startswith(f"{_IDL_SEP}IDL: "):
            typs = {}
            for part in text.split(_IDL_SEP)[1:]:
                typs.update(get_types_from_idl(part.split("\n", 1)[1]))
        else:
            typs = dict(get_types_from_idl(text))
    except (TypesysError, ValueError, IndexError, KeyError) as exc:
        raise DataError(f"definition of {msgtype} does not parse: {exc}") from exc
    if msgtype not in typs:
        raise DataError(f"definition of {msgtype} does not define it (defines {', '.join(sorted(typs)) or 'nothing'})")
    return typs


def _same(a: Any, b: Any) -> bool:
    # As rosbags compares in Typestore.register: field names case-insensitively, types exactly.
    return [(f[0].lower(), f[1]) for f in a[1]] == [(f[0].lower(), f[1]) for f in b[1]]


class BagTypes:
    """A typestore for one bag: Jazzy types, overridden by the definitions the bag carries.

    A bag's own definition describes its bytes, so it wins over Jazzy's (a Humble ``sensor_msgs/msg/Range``
    lacks Jazzy's ``variance``). Types whose definition differs from Jazzy's are listed in ``differs``:
    those cannot be re-deserialized with this machine's rclpy.
    """

    def __init__(self, definitions: Mapping[str, dict[str, Any]] | None = None) -> None:
        base = jazzy_typestore()
        merged: dict[str, Any] = {}
        for typs in (definitions or {}).values():
            merged.update(typs)
        self.differs: frozenset[str] = frozenset(
            n for n, d in merged.items() if n in base.fielddefs and not _same(base.fielddefs[n], d)
        )
        if self.differs:
            store = get_typestore(Stores.EMPTY)
            store.register({**base.fielddefs, **merged})
        else:
            store = base
            new = {n: d for n, d in merged.items() if n not in base.fielddefs}
            if new:
                store.register(new)
        self.store: Typestore = store

    def __contains__(self, msgtype: str) -> bool:
        return msgtype in self.store.types

    def deserialize(self, data: bytes | memoryview, msgtype: str) -> Any:
        """CDR bytes -> rosbags message of ``msgtype``."""
        return self.store.deserialize_cdr(data, msgtype)


def typestore_with(texts: Mapping[str, str], *, base: Typestore | None = None) -> Typestore:
    """Jazzy (or ``base``) plus the types given as ``{msgtype: .msg text}``; identical re-definitions are fine.

    Raises:
        DataError: a text does not parse, or redefines a type present with another definition.
    """
    store = base if base is not None else jazzy_typestore()
    typs: dict[str, Any] = {}
    for name, text in texts.items():
        typs.update(parse_definition(name, text))
    try:
        store.register(typs)
    except TypesysError as exc:
        raise DataError(str(exc)) from exc
    return store


def types_from_msg_dir(
    package_dir: str | Path, *, only: Iterable[str] | None = None, warn: Callable[[str], None] | None = None
) -> dict[str, str]:
    """``{pkg/msg/Name: text}`` for every ``msg/*.msg`` of an interface package folder (e.g. gem_occ_interfaces)."""
    root = Path(package_dir)
    pkg = root.name
    wanted = set(only) if only is not None else None
    out: dict[str, str] = {}
    for f in sorted((root / "msg").glob("*.msg")):
        name = f"{pkg}/msg/{f.stem}"
        if wanted is None or name in wanted:
            out[name] = f.read_text()
    if wanted is not None and (missing := wanted - out.keys()) and warn:
        warn(f"{root}: no definition for {', '.join(sorted(missing))}")
    return out
