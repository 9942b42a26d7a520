"""Fixtures of the reliability tests: those of the node tests (test/ros/conftest.py), shared by loading that file."""

from __future__ import annotations

import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location(
    "gem_occ_test_ros_conftest", Path(__file__).resolve().parents[1] / "ros" / "conftest.py"
)
assert _spec is not None and _spec.loader is not None
_ros = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_ros)

NodeProcess = _ros.NodeProcess
node_command = _ros.node_command
client = _ros.client
start_node = _ros.start_node
write_params = _ros.write_params

__all__ = ["NodeProcess", "client", "node_command", "start_node", "write_params"]
