"""The gem-occ command: sub-commands listed, bad input gives a one-line error and non-zero exit."""

from __future__ import annotations

import subprocess
import sys

from gem_occ_ros.cli import COMMANDS, build_parser


def test_every_registered_command_module_that_exists_is_reachable():
    parser = build_parser()
    text = parser.format_help()
    assert "COMMAND" in text
    for name in COMMANDS:
        if " " not in name:
            continue
        group = name.split(" ")[0]
        # A group appears once any of its modules exists.
        assert group in text or not any(n.startswith(group + " ") for n in COMMANDS)


def test_unknown_command_exits_non_zero():
    proc = subprocess.run([sys.executable, "-m", "gem_occ_ros.cli", "no-such-command"], capture_output=True, text=True)
    assert proc.returncode != 0
    assert "invalid choice" in proc.stderr
