"""Shared fixtures. ROS 2 traffic of the test run stays on this host, in its own domain."""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
REALDATA = REPO.parent / "shared" / "realdata"
FASTDDS_PROFILE = REPO / "config" / "fastdds_localhost.xml"


def _ros_domain_id() -> int:
    # A distinct domain per test run: parallel runs (other checkouts, CI) never see each other.
    # 1..100 keeps Fast DDS's port formula within range on Linux.
    return 1 + os.getpid() % 100


# Set before any rclpy import in this process, and inherited by every subprocess the tests start.
os.environ.setdefault("ROS_DOMAIN_ID", str(_ros_domain_id()))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(FASTDDS_PROFILE)
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")


@pytest.fixture(scope="session")
def ros_env() -> dict[str, str]:
    """Environment for ROS 2 subprocesses: localhost only, this run's domain, the repo's DDS profile."""
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    return env


@pytest.fixture(scope="session")
def python_exe() -> str:
    """The interpreter of the venv running the tests."""
    return sys.executable


@pytest.fixture(scope="session")
def realdata() -> Path:
    """../shared/realdata, or skip when this checkout has no shared data beside it."""
    if not REALDATA.is_dir():
        pytest.skip(f"real data folder {REALDATA} is absent")
    return REALDATA


@pytest.fixture
def rclpy_context() -> Iterator[object]:
    """An initialised rclpy Context of its own, shut down after the test."""
    import rclpy

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)
