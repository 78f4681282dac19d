"""`genu serve`: run the backend with uvicorn."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from backend.settings import BackendSettings
from controller.settings import load


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="genu serve", description="run the Genu backend")
    parser.add_argument("--host", help="listen address (default from settings: 127.0.0.1)")
    parser.add_argument("--port", type=int, help="listen port (default 8000)")
    parser.add_argument("--db", help="SQLite database file")
    parser.add_argument(
        "--no-controller",
        action="store_true",
        help="start without a controller link (records and exports only)",
    )
    args = parser.parse_args(list(argv))
    overrides: dict[str, object] = {}
    if args.host:
        overrides["host"] = args.host
    if args.port:
        overrides["port"] = args.port
    if args.db:
        overrides["db_path"] = args.db
    settings = load(BackendSettings, **overrides)

    import uvicorn

    from backend.app import create_app
    from backend.device_link import DeviceLink, connect_controller

    link: DeviceLink | None = None
    if not args.no_controller:
        try:
            link = connect_controller(settings)
        except ImportError as exc:
            print(f"genu serve: controller link unavailable ({exc}); use --no-controller", file=sys.stderr)
            return 2
    app = create_app(settings, link)
    uvicorn.run(app, host=settings.host, port=settings.port, log_level="info")
    return 0
