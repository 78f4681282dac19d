"""`genu serve`: run the backend with uvicorn, and the 3D knee view beside it.

The knee view (backend/viser_scene.py) is a viser server on loopback, port `viser_port` of the
settings (`GENU_VISER_PORT`, `--viser-port`; 0 runs none); it follows the controller's telemetry
(newest sample only) and the console embeds it through the backend, under its login (GET /api/viser
names /viser/live/, backend/viser_proxy.py).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import TypedDict

from backend.settings import BackendSettings, trusted_proxy_list
from controller.contract.errors import ConfigurationError
from controller.settings import load


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="genu serve", description="run the Genu backend")
    parser.add_argument("--host", help="listen address (default from settings: 127.0.0.1)")
    parser.add_argument("--port", type=int, help="listen port (default 8000)")
    parser.add_argument("--db", help="SQLite database file")
    parser.add_argument("--viser-port", type=int, help="3D knee view port on 127.0.0.1 (8010; 0: none)")
    parser.add_argument("--tls-cert", help="TLS certificate (PEM); with --tls-key serves HTTPS")
    parser.add_argument("--tls-key", help="TLS private key (PEM)")
    parser.add_argument(
        "--self-signed",
        action="store_true",
        help="serve HTTPS with a self-signed certificate made beside the database (demos only)",
    )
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
    if args.viser_port is not None:
        overrides["viser_port"] = args.viser_port
    if args.tls_cert:
        overrides["tls_cert_path"] = args.tls_cert
    if args.tls_key:
        overrides["tls_key_path"] = args.tls_key
    settings = load(BackendSettings, **overrides)
    from backend.tls import check_exposure, make_self_signed

    if args.self_signed and not settings.tls_enabled:
        cert, key = make_self_signed(settings.db_path.parent / "tls", settings.host)
        settings = settings.model_copy(update={"tls_cert_path": cert, "tls_key_path": key})
        print(
            f"genu serve: self-signed certificate {cert} (browsers will warn: a demo only)", file=sys.stderr
        )
    try:
        check_exposure(settings)
    except ConfigurationError as exc:
        print(f"genu serve: {exc}", file=sys.stderr)
        return 2

    import uvicorn

    from backend.app import StartupHook, create_app
    from backend.device_link import DeviceLink, connect_controller
    from backend.viser_scene import KneeViews, knee_scene_hook

    link: DeviceLink | None = None
    if not args.no_controller:
        try:
            link = connect_controller(settings)
        except ImportError as exc:
            print(f"genu serve: controller link unavailable ({exc}); use --no-controller", file=sys.stderr)
            return 2
    # The 3D view listens on loopback whatever the API's address: it has no login of its own.
    hooks: tuple[StartupHook, ...] = (knee_scene_hook(settings.viser_port),) if settings.viser_port else ()
    app = create_app(settings, link, startup_hooks=hooks)
    try:
        uvicorn.run(
            app, host=settings.host, port=settings.port, log_level="info", **uvicorn_options(settings)
        )
    finally:
        views = app.state.services.extras.get("knee_views")
        if isinstance(views, KneeViews):
            views.close()
    return 0


class UvicornOptions(TypedDict, total=False):
    proxy_headers: bool
    forwarded_allow_ips: list[str]
    server_header: bool
    ssl_certfile: str
    ssl_keyfile: str


def uvicorn_options(settings: BackendSettings) -> UvicornOptions:
    """uvicorn's options for these settings: proxy headers only from GENU_TRUSTED_PROXIES (uvicorn
    itself would believe X-Forwarded-For from 127.0.0.1, so every local client could pick its address)."""
    trusted = trusted_proxy_list(settings.trusted_proxies)
    options: UvicornOptions = {
        "proxy_headers": bool(trusted),
        "forwarded_allow_ips": trusted or [],
        "server_header": False,
    }
    if settings.tls_enabled:
        options["ssl_certfile"] = str(settings.tls_cert_path)
        options["ssl_keyfile"] = str(settings.tls_key_path)
    return options
