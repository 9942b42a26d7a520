"""Tests of msg_adapters/time.py."""

from __future__ import annotations

from decimal import Decimal
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from msg_adapters import AdapterError, make_header, ns_to_stamp, sec_to_stamp, stamp_to_ns, stamp_to_sec
from msg_adapters.time import to_stamp


@pytest.mark.parametrize(
    ("t", "sec", "nanosec"),
    [
        (1.1, 1, 100_000_000),
        (0.3, 0, 300_000_000),
        (2.675, 2, 675_000_000),
        (1e-9, 0, 1),
        (-0.5, -1, 500_000_000),
        (7, 7, 0),
        (np.float32(0.5), 0, 500_000_000),
        (np.int64(3), 3, 0),
        (Decimal("1757502238.482648699"), 1757502238, 482648699),
        (Fraction(1, 3), 0, 333_333_333),
    ],
)
def test_sec_to_stamp_exact(flavour, t, sec, nanosec):
    s = sec_to_stamp(t, flavour.msg_type)
    assert (s.sec, s.nanosec) == (sec, nanosec)
    assert type(s) is flavour.cls("builtin_interfaces/msg/Time")


def test_stamp_to_sec_and_ns(flavour):
    s = flavour.wire(ns_to_stamp(1757502238_482648699, flavour.msg_type))
    assert stamp_to_ns(s) == 1757502238_482648699
    assert stamp_to_sec(s) == 1757502238482648699 / 10**9


@given(st.integers(min_value=-(2**31) * 10**9, max_value=(2**31 - 1) * 10**9 + 999_999_999))
def test_ns_round_trip(ns):
    assert stamp_to_ns(ns_to_stamp(ns)) == ns


@given(st.integers(min_value=0, max_value=10**6 * 10**9))
def test_sec_round_trip_below_float_precision(ns):
    # Up to 1e6 s a float carries sub-nanosecond resolution, so seconds round-trip exactly.
    assert stamp_to_ns(sec_to_stamp(stamp_to_sec(ns_to_stamp(ns)))) == ns


def test_header(flavour):
    h = flavour.wire(make_header(2.25, "map", msg_type=flavour.msg_type))
    assert h.frame_id == "map" and stamp_to_ns(h.stamp) == 2_250_000_000


def test_to_stamp_copies_other_flavour(typestore):
    rb_time = typestore.types["builtin_interfaces/msg/Time"](sec=4, nanosec=5)
    rclpy_time = to_stamp(rb_time, type(sec_to_stamp(0.0)))
    assert (rclpy_time.sec, rclpy_time.nanosec) == (4, 5)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), "1.0", None, True, 2.0**40])
def test_sec_to_stamp_rejects(bad):
    with pytest.raises(AdapterError, match="stamp"):
        sec_to_stamp(bad)


def test_stamp_rejects_bad_nanosec(typestore):
    bad = typestore.types["builtin_interfaces/msg/Time"](sec=1, nanosec=2_000_000_000)
    with pytest.raises(AdapterError, match=r"stamp\.nanosec"):
        stamp_to_ns(bad)
    with pytest.raises(AdapterError, match="stamp"):
        stamp_to_sec(object())


def test_wrong_msg_type_class(typestore):
    with pytest.raises(AdapterError, match="msg_type: expected a builtin_interfaces/msg/Time class"):
        sec_to_stamp(1.0, typestore.types["std_msgs/msg/Header"])
