"""Fixtures of the node tests: start ``gem_occ_node`` as a real process with a params file, and a DDS client."""

from __future__ import annotations

import shutil
import signal
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import rclpy  # noqa: F401  (a hard dependency: its absence fails the node tests instead of skipping them)

from gem_occ_ros.config import MapperConfig


def node_command() -> list[str]:
    """The ``gem_occ_node`` console script of this venv (or the module, if the script is not installed)."""
    script = Path(sys.executable).with_name("gem_occ_node")
    if script.exists():
        return [str(script)]
    found = shutil.which("gem_occ_node")
    return [found] if found else [sys.executable, "-m", "gem_occ_ros.ros.node"]


def _write_params(path: Path, cfg: MapperConfig, **overrides: object) -> Path:
    """A params file of ``cfg`` with dotted ``overrides`` (``node__queue_size=2`` -> node.queue_size)."""
    for key, value in overrides.items():
        target = cfg
        *parents, leaf = key.split("__")
        for p in parents:
            target = getattr(target, p)
        setattr(target, leaf, value)
    cfg.to_yaml(path)
    return path


@pytest.fixture
def write_params() -> Callable[..., Path]:
    """``write_params(path, cfg, node__queue_size=2, ...)``: a params file of cfg with dotted overrides."""
    return _write_params


class NodeProcess:
    """A running gem_occ_node; ``stop()`` sends SIGINT (or SIGTERM) and returns the exit code and output."""

    def __init__(self, proc: subprocess.Popen, log: Path) -> None:
        self.proc, self.log = proc, log

    def output(self) -> str:
        return self.log.read_text(errors="replace")

    def stop(self, sig: int = signal.SIGINT, timeout: float = 30.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
                raise AssertionError(f"gem_occ_node did not stop on signal {sig}:\n{self.output()[-3000:]}") from None
        return self.proc.returncode


@pytest.fixture
def start_node(ros_env, tmp_path) -> Iterator[Callable[..., NodeProcess]]:
    """Factory: ``start_node(params_path, name=...)`` -> NodeProcess (cwd tmp_path). Every process is ended."""
    started: list[NodeProcess] = []

    def start(params: Path, *, name: str = "node", extra: list[str] | None = None) -> NodeProcess:
        log = tmp_path / f"{name}.log"
        fh = log.open("w")
        cmd = [*node_command(), "--ros-args", "--params-file", str(params), *(extra or [])]
        proc = subprocess.Popen(cmd, cwd=tmp_path, env=ros_env, stdout=fh, stderr=subprocess.STDOUT)
        fh.close()
        np_ = NodeProcess(proc, log)
        started.append(np_)
        return np_

    yield start
    for p in started:
        if p.proc.poll() is None:
            p.proc.kill()
            p.proc.wait()


@pytest.fixture
def client(rclpy_context):
    from gem_occ_ros.ros.client import GemOccClient

    c = GemOccClient(context=rclpy_context)
    yield c
    c.close()
