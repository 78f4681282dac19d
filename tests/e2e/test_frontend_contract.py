"""The console's own checks, run with the rest of the suite: its unit tests (vitest) and the
generated API client being in step with the backend's OpenAPI schema."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from backend.app import create_app
from backend.settings import BackendSettings

FRONTEND = Path(__file__).resolve().parents[2] / "frontend"


def test_checked_in_schema_matches_the_backend(tmp_path: Path) -> None:
    app = create_app(BackendSettings(db_path=tmp_path / "schema.sqlite"))
    live = app.openapi()
    app.state.services.store.close()
    checked_in = json.loads((FRONTEND / "openapi.json").read_text())
    assert checked_in == json.loads(json.dumps(live)), (
        "frontend/openapi.json is out of date with the backend: run `cd frontend && npm run gen:api`"
        " and fix what the type check then reports"
    )


def test_console_unit_tests_pass() -> None:
    if shutil.which("npx") is None or not (FRONTEND / "node_modules").is_dir():
        pytest.skip("node and frontend/node_modules are needed (./scripts/setup installs them)")
    result = subprocess.run(
        ["npx", "vitest", "--run", "--reporter=dot"],
        cwd=FRONTEND,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-2000:]
    assert "passed" in result.stdout
