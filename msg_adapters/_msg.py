"""Private helpers shared by the adapters: message classes of either flavour, byte buffers, error guard.

Two message flavours are supported with the same code:
- rclpy (generated ``sensor_msgs.msg.Image`` ...): byte arrays are ``array.array('B')``.
- rosbags (dataclasses from a typestore): byte and float arrays are ``numpy.ndarray``.
"""

from __future__ import annotations

import array
import dataclasses
import functools
import importlib
import sys
from collections.abc import Callable
from typing import Any, ParamSpec, TypeVar

import numpy as np

from msg_adapters.errors import AdapterError

__all__ = ["as_uint8", "bytes_field", "guard", "is_rosbags", "related", "resolve", "ros_type_name"]

P = ParamSpec("P")
R = TypeVar("R")

# Exceptions that numpy / attribute access raise on malformed input; they are re-raised as AdapterError.
_WRAPPED = (ValueError, TypeError, AttributeError, IndexError, KeyError, OverflowError, ArithmeticError)


def guard(what: str) -> Callable[[Callable[P, R]], Callable[P, R]]:
    """Decorate a public adapter so that only AdapterError escapes; ``what`` names the input in messages."""

    def deco(fn: Callable[P, R]) -> Callable[P, R]:
        @functools.wraps(fn)
        def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
            try:
                return fn(*args, **kwargs)
            except AdapterError:
                raise
            except _WRAPPED as e:
                raise AdapterError(what, f"cannot convert ({type(e).__name__}: {e})") from e

        return wrapper

    return deco


def is_rosbags(cls: type) -> bool:
    """True for rosbags message classes (dataclasses), False for rclpy generated classes."""
    return dataclasses.is_dataclass(cls)


def ros_type_name(cls: type) -> str | None:
    """``pkg/msg/Name`` of a message class of either flavour, or None if it cannot be told."""
    name = getattr(cls, "__msgtype__", None)
    if isinstance(name, str):
        return name
    parts = getattr(cls, "__module__", "").split(".")
    if len(parts) >= 2 and parts[1] == "msg":
        return f"{parts[0]}/msg/{cls.__name__}"
    return None


def _default_class(ros_name: str) -> type:
    pkg, _, name = ros_name.split("/")
    try:
        # Imported lazily so that msg_adapters imports in a process without ROS 2.
        return getattr(importlib.import_module(f"{pkg}.msg"), name)
    except (ImportError, AttributeError) as e:
        raise AdapterError(
            "msg_type", f"{ros_name} is not importable here ({e}); pass msg_type (a rosbags class or typestore)"
        ) from e


def resolve(msg_type: Any, ros_name: str) -> type:
    """Return the class for ``ros_name``.

    Args:
        msg_type: None (rclpy class, imported lazily), a message class (checked against ``ros_name``), or a
            rosbags ``Typestore`` (looked up in its ``types``).
        ros_name: Expected type, e.g. ``"sensor_msgs/msg/Image"``.
    """
    if msg_type is None:
        return _default_class(ros_name)
    if isinstance(msg_type, type):
        got = ros_type_name(msg_type)
        if got is not None and got != ros_name:
            raise AdapterError("msg_type", f"expected a {ros_name} class, got {got}")
        return msg_type
    types = getattr(msg_type, "types", None)
    if isinstance(types, dict):
        if ros_name not in types:
            raise AdapterError("msg_type", f"typestore has no {ros_name}")
        return types[ros_name]
    raise AdapterError("msg_type", f"expected None, a message class or a rosbags typestore, got {type(msg_type)!r}")


def related(cls: type, ros_name: str) -> type:
    """Class of another message type (e.g. the Header inside an Image) of the same flavour as ``cls``."""
    if not is_rosbags(cls):
        return _default_class(ros_name)
    found = getattr(sys.modules.get(cls.__module__), ros_name.replace("/", "__"), None)
    if found is not None:
        return found
    from rosbags.typesys import Stores, get_typestore  # only reached for rosbags classes

    return get_typestore(Stores.ROS2_JAZZY).types[ros_name]


def bytes_field(cls: type, arr: np.ndarray) -> Any:
    """Value for a ``uint8[]`` field of ``cls`` holding the raw bytes of ``arr`` (one copy, owned by the message).

    rclpy: an ``array.array('B')`` filled with ``frombytes`` (a memcpy; assigning it skips the generated setter's
    per-element conversion). rosbags: a 1-D uint8 ndarray, which its CDR serializer requires.
    """
    flat = np.ascontiguousarray(arr).reshape(-1).view(np.uint8)
    if is_rosbags(cls):
        return flat.copy()
    out = array.array("B")
    out.frombytes(flat.data)
    return out


def as_uint8(data: Any, field: str) -> np.ndarray:
    """View a message's ``uint8[]`` field (array.array, bytes, memoryview, ndarray or list) as a 1-D uint8 array."""
    if isinstance(data, np.ndarray):
        if data.dtype.itemsize != 1 or data.dtype.kind not in "uib":
            raise AdapterError(field, f"expected uint8 bytes, got an array of dtype {data.dtype}")
        return data.reshape(-1).view(np.uint8)
    if isinstance(data, (bytes, bytearray, memoryview, array.array)):
        mv = memoryview(data)
        if mv.itemsize != 1:
            raise AdapterError(field, f"expected bytes, got a buffer of item size {mv.itemsize}")
        return np.frombuffer(mv, dtype=np.uint8)
    if isinstance(data, (list, tuple)):
        # Slow path (hand-built test messages); real messages never take it.
        values = np.asarray(data)
        if values.size and (values.dtype.kind not in "iu" or values.min() < 0 or values.max() > 255):
            raise AdapterError(field, "expected a sequence of integers in [0, 255]")
        return values.astype(np.uint8).reshape(-1)
    raise AdapterError(field, f"expected bytes, got {type(data).__name__}")
