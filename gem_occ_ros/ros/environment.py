"""The environment of the processes a command starts on the live ROS 2 graph: this host only, a domain of its own.

``gem-occ demo`` and ``gem-occ bench node`` start a node and talk to it; neither may join another graph on the
network or the user's own domain, so both take their environment from :func:`local_ros_environment`.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

from gem_occ_ros.errors import DataError

__all__ = ["DOMAIN_ENV", "fastdds_profile", "local_ros_environment", "stop_process", "use_local_transport"]

DOMAIN_ENV = "GEM_OCC_DOMAIN_ID"
"""Set it to choose the domain id of a demo or node bench; otherwise one is derived from the process id."""

_REPO = Path(__file__).resolve().parents[2]


def fastdds_profile() -> Path:
    """The loopback + shared-memory Fast DDS profile (the checkout's, else the installed one)."""
    for cand in (
        _REPO / "config" / "fastdds_localhost.xml",
        Path(sys.prefix) / "share/gem_occ_ros/config/fastdds_localhost.xml",
    ):
        if cand.is_file():
            return cand
    raise DataError("config/fastdds_localhost.xml not found")


def local_ros_environment(domain_id: int | None = None) -> dict[str, str]:
    """``os.environ`` with localhost-only discovery, the profile, and a domain id of this run's own.

    An inherited ``ROS_DOMAIN_ID`` is overridden: the domain is ``domain_id``, else ``$GEM_OCC_DOMAIN_ID``,
    else 120 + pid % 80 (clear of the ids 1..100 the test suite claims).
    """
    env = dict(os.environ)
    if domain_id is None:
        chosen = env.get(DOMAIN_ENV, "").strip()
        try:
            domain_id = int(chosen) if chosen else 120 + os.getpid() % 80
        except ValueError as exc:
            raise DataError(f"{DOMAIN_ENV}={chosen!r}: expected an integer domain id") from exc
    if not 0 <= domain_id <= 232:
        raise DataError(f"ROS domain id {domain_id} is outside 0..232")
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(fastdds_profile())
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env["PYTHONUNBUFFERED"] = "1"
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(_REPO), env.get("PYTHONPATH", "")) if p)
    return env


def use_local_transport(env: dict[str, str]) -> int:
    """Make this process's own ROS 2 participants localhost-only as in ``env``; returns ``env``'s domain id.

    The domain id is not written into ``os.environ``: the caller passes it to ``rclpy.init(domain_id=...)``, so
    a process that runs several commands (a test session) keeps its own domain for everything else.
    """
    for key in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTRTPS_DEFAULT_PROFILES_FILE", "RMW_IMPLEMENTATION"):
        os.environ[key] = env[key]
    return int(env["ROS_DOMAIN_ID"])


def stop_process(proc: subprocess.Popen[bytes], *, timeout: float = 30.0) -> int:
    """End a node the command started: SIGINT (the node saves and shuts down cleanly), SIGKILL after ``timeout``."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return int(proc.returncode)
