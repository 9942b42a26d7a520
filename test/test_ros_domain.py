"""test/conftest.py gives each test run a ROS domain of its own, whatever ROS_DOMAIN_ID the shell exports."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

CONFTEST = Path(__file__).with_name("conftest.py")
# Load the root conftest as a test run does, then print the domain it chose.
PROBE = f"""
import importlib.util, os
spec = importlib.util.spec_from_file_location("root_conftest", {str(CONFTEST)!r})
spec.loader.exec_module(importlib.util.module_from_spec(spec))
print(os.environ["ROS_DOMAIN_ID"])
"""


def _domain_of_a_new_run(**env: str) -> int:
    full = {k: v for k, v in os.environ.items() if k != "GEM_OCC_TEST_DOMAIN_ID"} | env
    out = subprocess.run([sys.executable, "-c", PROBE], env=full, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return int(out.stdout)


def test_an_exported_domain_is_not_inherited_and_runs_do_not_share_one():
    ours = int(os.environ["ROS_DOMAIN_ID"])
    other = _domain_of_a_new_run(ROS_DOMAIN_ID="0")
    assert other != 0 and 1 <= other <= 100
    if not os.environ.get("GEM_OCC_TEST_DOMAIN_ID"):
        assert other != ours  # this run holds its domain while it lives: a concurrent run takes another


def test_a_domain_chosen_for_the_tests_is_used():
    assert _domain_of_a_new_run(ROS_DOMAIN_ID="0", GEM_OCC_TEST_DOMAIN_ID="42") == 42
