from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

from controller.cli import SUBCOMMANDS, main


def test_help_lists_every_subcommand(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for name in SUBCOMMANDS:
        assert name in out


def test_unknown_subcommand_is_an_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["fly"]) == 2
    assert "unknown command" in capsys.readouterr().err


@pytest.mark.parametrize("name", sorted(SUBCOMMANDS))
def test_every_subcommand_resolves_to_a_callable(name: str) -> None:
    module_name, func = SUBCOMMANDS[name][0].split(":")
    assert callable(getattr(importlib.import_module(module_name), func))


def test_installed_entry_point_runs() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "controller.cli", "--help"], capture_output=True, text=True, check=True
    )
    assert "genu" in out.stdout
