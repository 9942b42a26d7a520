"""builtin_interfaces/Time and std_msgs/Header helpers with exact integer nanoseconds."""

from __future__ import annotations

import math
from fractions import Fraction
from numbers import Real
from typing import Any

import numpy as np

from gem_occ_ros.units import NS_PER_S
from msg_adapters._msg import guard, related, resolve, ros_type_name
from msg_adapters.errors import AdapterError

__all__ = ["StampLike", "make_header", "ns_to_stamp", "sec_to_stamp", "stamp_to_ns", "stamp_to_sec", "to_stamp"]

StampLike = Any
"""A stamp given to a builder: None (zero), seconds (int/float/Fraction/Decimal) or a Time message of either flavour."""

_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1


@guard("stamp")
def stamp_to_ns(stamp: Any) -> int:
    """Return a ``builtin_interfaces/Time`` (rclpy or rosbags) as exact integer nanoseconds.

    Use this (not seconds) as a key when matching stamps: float seconds of epoch times lose ~100 ns.
    """
    sec, nanosec = int(stamp.sec), int(stamp.nanosec)
    if not 0 <= nanosec < NS_PER_S:
        raise AdapterError("stamp.nanosec", f"{nanosec} is outside [0, 1e9)")
    return sec * NS_PER_S + nanosec


def stamp_to_sec(stamp: Any) -> float:
    """Return a Time message as float seconds (correctly rounded from the exact nanoseconds)."""
    return stamp_to_ns(stamp) / NS_PER_S  # int / int true division is correctly rounded


@guard("stamp")
def ns_to_stamp(ns: int, msg_type: Any = None) -> Any:
    """Build a Time message from integer nanoseconds (``nanosec`` in [0, 1e9) also for negative times).

    Args:
        ns: Nanoseconds since the epoch.
        msg_type: None (rclpy ``builtin_interfaces.msg.Time``), a Time class, or a rosbags typestore.
    """
    if isinstance(ns, bool) or not isinstance(ns, (int, np.integer)):
        raise AdapterError("stamp", f"expected integer nanoseconds, got {type(ns).__name__}")
    sec, nanosec = divmod(int(ns), NS_PER_S)
    if not _INT32_MIN <= sec <= _INT32_MAX:
        raise AdapterError("stamp.sec", f"{sec} s does not fit in int32")
    return resolve(msg_type, "builtin_interfaces/msg/Time")(sec=sec, nanosec=nanosec)


def _sec_to_ns(t: Any) -> int:
    numeric = isinstance(t, (Real, np.floating, np.integer)) or hasattr(t, "as_integer_ratio")  # Decimal too
    if isinstance(t, bool) or not numeric:
        raise AdapterError("stamp", f"expected seconds as a number, got {type(t).__name__}")
    if isinstance(t, (np.floating, np.integer)):
        t = t.item()
    if isinstance(t, float) and not math.isfinite(t):
        raise AdapterError("stamp", f"{t} is not finite")
    # Fraction is the exact value of the float, so rounding happens once, to the nearest nanosecond.
    return round(Fraction(t) * NS_PER_S)


@guard("stamp")
def sec_to_stamp(t: float, msg_type: Any = None) -> Any:
    """Build a Time message from seconds, rounded once to the nearest nanosecond (``1.1`` gives 1 s 100000000 ns).

    Args:
        t: Seconds (float, int, numpy scalar, Fraction or Decimal).
        msg_type: None (rclpy ``builtin_interfaces.msg.Time``), a Time class, or a rosbags typestore.
    """
    return ns_to_stamp(_sec_to_ns(t), msg_type)


def to_stamp(stamp: StampLike, time_cls: type) -> Any:
    """Convert a StampLike to an instance of ``time_cls`` (used by the message builders)."""
    if stamp is None:
        return time_cls(sec=0, nanosec=0)
    if hasattr(stamp, "sec") and hasattr(stamp, "nanosec"):
        return ns_to_stamp(stamp_to_ns(stamp), time_cls)
    return ns_to_stamp(_sec_to_ns(stamp), time_cls)


@guard("header")
def make_header(stamp: StampLike = None, frame_id: str = "", *, msg_type: Any = None) -> Any:
    """Build a ``std_msgs/Header``.

    Args:
        stamp: None (zero), seconds, or a Time message.
        frame_id: Frame name.
        msg_type: None (rclpy), a Header class, or a rosbags typestore.
    """
    cls = resolve(msg_type, "std_msgs/msg/Header")
    return header_for(cls, stamp, frame_id)


def header_for(cls: type, stamp: StampLike, frame_id: str) -> Any:
    """Header of the same flavour as message class ``cls`` (or ``cls`` itself when it is the Header class)."""
    if not isinstance(frame_id, str):
        raise AdapterError("header.frame_id", f"expected str, got {type(frame_id).__name__}")
    header_cls = cls if ros_type_name(cls) == "std_msgs/msg/Header" else related(cls, "std_msgs/msg/Header")
    time_cls = related(header_cls, "builtin_interfaces/msg/Time")
    return header_cls(stamp=to_stamp(stamp, time_cls), frame_id=frame_id)
