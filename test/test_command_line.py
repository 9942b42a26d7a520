"""The gem-occ command: every registered sub-command imports and answers --help; bad input fails clearly."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

from gem_occ_ros import cli
from gem_occ_ros.cli import COMMANDS, build_parser


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_registered_command_imports_and_answers_help(name, capsys):
    module, help_text = COMMANDS[name]
    mod = importlib.import_module(module)  # a registration without its module fails here, not silently
    assert callable(mod.add_arguments) and callable(mod.main), module
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args([*name.split(" "), "--help"])
    assert exc.value.code == 0, f"gem-occ {name} --help exited with {exc.value.code}"
    assert help_text in capsys.readouterr().out


def test_a_registration_without_its_module_fails_loudly(monkeypatch):
    monkeypatch.setitem(cli.COMMANDS, "no module", ("gem_occ_ros.no_such_module", "a command without code"))
    with pytest.raises(ImportError, match=r"gem-occ no module: its module gem_occ_ros\.no_such_module"):
        build_parser()


def test_unknown_command_exits_non_zero():
    proc = subprocess.run([sys.executable, "-m", "gem_occ_ros.cli", "no-such-command"], capture_output=True, text=True)
    assert proc.returncode != 0
    assert "invalid choice" in proc.stderr
