"""The backend as its own process for the schema tests: the app `genu serve` runs, under uvicorn on
a loopback port, with its real SQLite file, and the test suite's stand-in for the controller's link
(tests/backend/conftest.py `FakeController`) so that the device operations answer as with a
controller.

    python -m tests.backend.launch_backend DB PORT
"""

from __future__ import annotations

import sys
from pathlib import Path

import uvicorn

from backend.app import create_app
from backend.serve import uvicorn_options
from backend.settings import BackendSettings
from controller.settings import load
from tests.backend.conftest import FakeController


def main(argv: list[str]) -> int:
    db_path, port = Path(argv[0]), int(argv[1])
    settings = load(BackendSettings, db_path=db_path, host="127.0.0.1", port=port, viser_port=0)
    app = create_app(settings, FakeController(), pump=False)
    uvicorn.run(app, host="127.0.0.1", port=port, log_level="warning", **uvicorn_options(settings))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
