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


DOMAIN_VAR = "GEM_OCC_TEST_DOMAIN_ID"
"""Set it to run the tests in one chosen domain (e.g. a CI job's own); otherwise each run claims a free one."""
_DOMAINS = range(1, 101)  # within Fast DDS's port formula on Linux, apart from the demo's own 120..199
_claim: list[object] = []  # the open lock file of the claimed domain, held for this process's lifetime


def _claim_domain_id() -> int:
    """A domain no other test run on this host holds: the first free one from 1 + pid % 100, locked until exit."""
    import fcntl
    import tempfile

    start = os.getpid() % len(_DOMAINS)
    for k in range(len(_DOMAINS)):
        domain = _DOMAINS[(start + k) % len(_DOMAINS)]
        fh = open(Path(tempfile.gettempdir()) / f"gem_occ_test_domain_{domain}.lock", "a")  # noqa: SIM115
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            continue
        _claim.append(fh)
        return domain
    raise RuntimeError(f"every ROS domain in {_DOMAINS} is held by another test run; set {DOMAIN_VAR}")


def _ros_domain_id() -> int:
    # Deliberately not an inherited ROS_DOMAIN_ID: one exported in the shell would put every run (and
    # parallel runs of other checkouts) in one domain, and the tests' nodes into the user's own ROS graph.
    chosen = os.environ.get(DOMAIN_VAR)
    if chosen:
        return int(chosen)
    return _claim_domain_id()


# Set before any rclpy import in this process, and inherited by every subprocess the tests start.
os.environ["ROS_DOMAIN_ID"] = str(_ros_domain_id())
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
