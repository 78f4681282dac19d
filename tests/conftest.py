"""Every test run has link keys of its own (controller/link/keys.py), made at first use in a private
directory; the processes the tests start inherit it through the environment.

The tests that run real processes or a browser against the wall clock are marked `serial`:
scripts/test runs them after the others, which share the cores (pytest-xdist). Those of
tests/integration are also marked `side_by_side`: a stack of `genu sim` and `genu controller` (some
with `genu serve`) at 200 Hz takes about half a core, and their timing tolerates a loaded machine by
design, so three of them run at a time; the browser tests, the benchmarks' smoke runs, the
in-process 1 kHz loops and procedure runs (their modules mark them serial) run alone (a smoke run
of the 1 kHz loop beside two stacks delayed a fault stop past its 20 ms limit)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest

from controller.link.keys import KEYS_DIR_ENV

if not os.environ.get(KEYS_DIR_ENV):
    os.environ[KEYS_DIR_ENV] = os.path.join(tempfile.mkdtemp(prefix="genu-test-keys-"), "link-keys")

#: `genu sim`, `genu controller` and `genu serve` as real processes on the wall clock.
_PROCESS_TESTS = Path(__file__).with_name("integration")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if item.path.is_relative_to(_PROCESS_TESTS):
            item.add_marker(pytest.mark.serial)
            item.add_marker(pytest.mark.side_by_side)
        elif item.get_closest_marker("e2e"):
            item.add_marker(pytest.mark.serial)
