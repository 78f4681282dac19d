"""Start the backend with its 3D view for the browser tests.

    python launch_backend.py DB PORT VISER_PORT [--controller]

The same app as `genu serve`, plus the knee scene hook so the live screen's iframe has a real viser
server behind it. Without --controller it runs with no controller link (like `--no-controller`);
with it, it connects to the controller endpoints named by the GENU_CONTROLLER_*_ENDPOINT settings.
Loopback only.
"""

from __future__ import annotations

import sys
from pathlib import Path

import uvicorn

from backend.app import create_app
from backend.device_link import DeviceLink, connect_controller
from backend.settings import BackendSettings
from backend.viser_scene import knee_scene_hook
from controller.settings import load


def main(argv: list[str]) -> int:
    db_path, port, viser_port = Path(argv[0]), int(argv[1]), int(argv[2])
    settings = load(BackendSettings, db_path=db_path, host="127.0.0.1", port=port)
    link: DeviceLink | None = connect_controller(settings) if "--controller" in argv[3:] else None
    app = create_app(settings, link, startup_hooks=(knee_scene_hook(viser_port),))
    uvicorn.run(app, host="127.0.0.1", port=port, log_level="warning")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
