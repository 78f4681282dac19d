"""The README's two set-up commands are the ones the project and CI actually run."""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _command_after(marker: str) -> str:
    text = (ROOT / "README.md").read_text()
    match = re.search(rf"<!-- {marker} -->\s*```(?:sh|bash)?\n(.+?)\n```", text, re.S)
    assert match, f"README.md has no fenced command after <!-- {marker} -->"
    lines = [ln for ln in match.group(1).splitlines() if ln.strip() and not ln.startswith("#")]
    assert len(lines) == 1, f"the {marker} block must hold exactly one command, found {lines}"
    return lines[0].strip()


def _executed_lines(script: Path) -> list[str]:
    lines = []
    for raw in script.read_text().splitlines():
        line = raw.strip()
        if not line or line.startswith("#") or line.startswith("set ") or line.startswith("cd "):
            continue
        lines.append(line)
    return lines


def test_ci_runs_exactly_the_readme_test_command() -> None:
    command = _command_after("test-command")
    assert _executed_lines(ROOT / ".ci" / "run") == [command]


def test_readme_commands_exist_and_are_executable() -> None:
    for marker in ("demo-command", "test-command"):
        command = _command_after(marker)
        path = ROOT / command.split()[0]
        assert path.is_file(), f"{command!r} names no file"
        assert path.stat().st_mode & stat.S_IXUSR, f"{path} is not executable"


def test_test_command_fails_when_pytest_collects_nothing() -> None:
    # pytest exits 5 when it collects no test; the suite must count that as a failure.
    script = (ROOT / "scripts" / "test").read_text()
    assert re.search(r'"\$rc" = 5', script) and "exit 1" in script


def test_both_commands_install_what_they_need() -> None:
    for name in ("demo", "test"):
        assert "./scripts/setup" in (ROOT / "scripts" / name).read_text()
    setup = (ROOT / "scripts" / "setup").read_text()
    for needed in ("-m venv", "pip install", "npm ci", "npm run", "apt-get install"):
        assert needed in setup, f"scripts/setup does not run {needed!r}"
    assert os.access(ROOT / "scripts" / "setup", os.X_OK)
