"""The drive the integration tests run on: `drive` is the simulated drive's kind (GENU_DRIVE).

A test that asks for `drive` (itself or through a fixture) runs on the drive GENU_DRIVE names (the
EPOS 24/5 by default); one marked `every_drive` runs on every drive Genu supports, the default one
first. `GENU_DRIVE=cia402 pytest tests/integration` runs the whole set on the CiA 402 profile.
`drive` is parametrized at module scope, so a module's orthosis starts once per drive.
"""

from __future__ import annotations

import pytest

from tests.integration.orthosis import DEFAULT_DRIVE, EVERY_DRIVE


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "every_drive: runs on every simulated drive, not only GENU_DRIVE's")


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    if "drive" in metafunc.fixturenames:
        every = metafunc.definition.get_closest_marker("every_drive") is not None
        drives = EVERY_DRIVE if every else (DEFAULT_DRIVE,)
        metafunc.parametrize("drive", drives, ids=[d.value for d in drives], scope="module")
