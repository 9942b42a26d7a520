"""Fixtures for msg_adapters tests: both message flavours and real wire round trips."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore


@pytest.fixture(scope="session")
def typestore() -> Any:
    return get_typestore(Stores.ROS2_JAZZY)


@dataclass
class Flavour:
    """How to build messages of one flavour and push them through that flavour's CDR serializer."""

    name: str
    msg_type: Any  # passed as msg_type= to builders
    wire: Callable[[Any], Any]  # serialize -> deserialize with the same flavour
    cls: Callable[[str], type]  # "sensor_msgs/msg/Image" -> class


def _rclpy_flavour() -> Flavour:
    def cls(name: str) -> type:
        pkg, _, typ = name.split("/")
        return getattr(importlib.import_module(f"{pkg}.msg"), typ)

    return Flavour("rclpy", None, lambda m: deserialize_message(serialize_message(m), type(m)), cls)


def _rosbags_flavour(ts: Any) -> Flavour:
    return Flavour(
        "rosbags",
        ts,
        lambda m: ts.deserialize_cdr(ts.serialize_cdr(m, m.__msgtype__), m.__msgtype__),
        lambda name: ts.types[name],
    )


@pytest.fixture(params=["rclpy", "rosbags"])
def flavour(request: pytest.FixtureRequest, typestore: Any) -> Flavour:
    return _rclpy_flavour() if request.param == "rclpy" else _rosbags_flavour(typestore)


@pytest.fixture
def to_rosbags(typestore: Any) -> Callable[[Any, str], Any]:
    """Serialize an rclpy message with rclpy and deserialize it with rosbags (cross-implementation wire check)."""
    return lambda msg, name: typestore.deserialize_cdr(serialize_message(msg), name)


@pytest.fixture
def to_rclpy(typestore: Any) -> Callable[[Any], Any]:
    """Serialize a rosbags message with rosbags and deserialize it with rclpy."""

    def convert(msg: Any) -> Any:
        pkg, _, typ = msg.__msgtype__.split("/")
        cls = getattr(importlib.import_module(f"{pkg}.msg"), typ)
        return deserialize_message(bytes(typestore.serialize_cdr(msg, msg.__msgtype__)), cls)

    return convert
