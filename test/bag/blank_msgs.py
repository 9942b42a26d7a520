"""rosbags messages with every field not given set to its zero value (rosbags classes have no field defaults)."""

from __future__ import annotations

from typing import Any

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.typesys.store import Typestore

__all__ = ["blank"]

_NUMPY = {
    "bool": np.bool_,
    "byte": np.uint8,
    "char": np.uint8,
    "octet": np.uint8,
    "int8": np.int8,
    "uint8": np.uint8,
    "int16": np.int16,
    "uint16": np.uint16,
    "int32": np.int32,
    "uint32": np.uint32,
    "int64": np.int64,
    "uint64": np.uint64,
    "float32": np.float32,
    "float64": np.float64,
}


def _zero(store: Typestore, node: int, detail: Any) -> Any:
    if node == Nodetype.BASE:
        name = detail[0]
        if name in ("string", "wstring"):
            return ""
        if name == "bool":
            return False
        return 0.0 if name.startswith("float") else 0
    if node == Nodetype.NAME:
        return blank(store, detail)
    (sub_node, sub_detail), length = detail
    n = length if node == Nodetype.ARRAY else 0
    if sub_node == Nodetype.BASE and sub_detail[0] in _NUMPY:
        # rosbags serializes numeric arrays and sequences from numpy arrays only.
        return np.zeros(n, dtype=_NUMPY[sub_detail[0]])
    return [_zero(store, sub_node, sub_detail) for _ in range(n)]


def blank(store: Typestore, msgtype: str, **values: Any) -> Any:
    """A ``msgtype`` message of ``store`` with ``values`` set and every other field zero, empty or blank.

    Raises:
        KeyError: ``msgtype`` is not in ``store``, or a value names no field of it.
    """
    _consts, fields = store.fielddefs[msgtype]
    names = {name for name, _ in fields}
    if unknown := set(values) - names:
        raise KeyError(f"{msgtype} has no field {', '.join(sorted(unknown))}")
    for name, (node, detail) in fields:
        if name not in values:
            values[name] = _zero(store, node, detail)
    return store.types[msgtype](**values)
