"""The gem-occ command: sub-commands listed, bad input gives a one-line error and non-zero exit."""

from __future__ import annotations

import importlib.util
import subprocess
import sys

from gem_occ_ros.cli import COMMANDS, build_parser


def test_every_command_whose_module_exists_is_reachable():
    parser = build_parser()
    for name, (module, _help) in COMMANDS.items():
        try:
            if importlib.util.find_spec(module) is None:
                continue
        except ModuleNotFoundError:  # its parent package is not there yet
            continue
        # parse_known_args raises SystemExit for an unknown sub-command; --help would exit 0.
        try:
            parser.parse_args([*name.split(" "), "--help"])
        except SystemExit as exc:
            assert exc.code == 0, f"gem-occ {name} is not registered"


def test_unknown_command_exits_non_zero():
    proc = subprocess.run([sys.executable, "-m", "gem_occ_ros.cli", "no-such-command"], capture_output=True, text=True)
    assert proc.returncode != 0
    assert "invalid choice" in proc.stderr
