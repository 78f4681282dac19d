"""The 3D views through the backend (backend/viser_proxy.py), against a real uvicorn and real viser
servers on loopback: the page and its WebSocket are forwarded for a clinician or trainee, and an
attacker's script without a login (or from another site, or as an admin) gets 401/403 on both,
with nothing reaching viser."""

from __future__ import annotations

import asyncio
import contextlib
import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import msgspec
import pytest
import uvicorn
import viser
from viser._messages import ViewerCameraMessage
from websockets.asyncio.client import connect
from websockets.exceptions import InvalidStatus
from websockets.typing import Subprotocol

from backend.accounts import create_account
from backend.app import create_app
from backend.context import Role
from backend.serve import uvicorn_options
from backend.viser_chrome import VIEW_STYLE_CSS
from backend.viser_proxy import LIVE_VIEW_PATH, VIEW_CSP
from backend.viser_scene import KneeScene, KneeViews, knee_scene_hook
from controller.errors import ConfigurationError
from tests.backend.conftest import PASSWORD, settings_for
from tests.backend.viser_client import wait_for_clients

PROTOCOL = Subprotocol(f"viser-v{viser.__version__}")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass(frozen=True)
class Served:
    base_url: str
    views: KneeViews

    @property
    def ws_url(self) -> str:
        # As viser's page opens it: the page's path without its trailing slash.
        return "ws://" + self.base_url.removeprefix("http://") + LIVE_VIEW_PATH.rstrip("/")

    def cookie(self, role: Role) -> str:
        """The session cookie of a fresh sign-in as `role` (as a browser holds it)."""
        with httpx.Client(base_url=self.base_url, timeout=30) as client:
            answer = client.post("/api/auth/login", json={"username": role.value, "password": PASSWORD})
            assert answer.status_code == 200, answer.text
            return "; ".join(f"{k}={v}" for k, v in client.cookies.items())


@pytest.fixture
def served(tmp_path: Path) -> Iterator[Served]:
    settings = settings_for(tmp_path)
    app = create_app(settings, pump=False, startup_hooks=(knee_scene_hook(_free_port()),))
    with app.state.services.store.write() as db:
        for role in Role:
            create_account(db, username=role.value, display_name=role.value.title(), role=role,
                           password=PASSWORD, now=time.time())  # fmt: skip
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", **uvicorn_options(settings)))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    while not server.started:
        time.sleep(0.01)
    views = app.state.services.extras["knee_views"]
    try:
        yield Served(f"http://127.0.0.1:{sock.getsockname()[1]}", views)
    finally:
        server.should_exit = True
        thread.join(timeout=10)
        views.close()


async def _socket_status(url: str, headers: dict[str, str]) -> int:
    """The HTTP status of a WebSocket upgrade (101 when it was accepted)."""
    try:
        async with connect(url, subprotocols=[PROTOCOL], additional_headers=headers, open_timeout=10):
            return 101
    except InvalidStatus as refused:
        return refused.response.status_code


def test_without_a_login_neither_the_page_nor_the_socket_reaches_viser(served: Served) -> None:
    origin = {"Origin": served.base_url}
    with httpx.Client(base_url=served.base_url) as client:
        for path in ("/viser/live", "/viser/live/", "/viser/live/index.html", "/viser/replay/"):
            assert client.get(path).status_code == 401, path
        forged = client.get("/viser/live/", headers={"Cookie": "genu_session=not-a-session"})
        assert forged.status_code == 401
    assert asyncio.run(_socket_status(served.ws_url, origin)) == 403
    forged_cookie = {**origin, "Cookie": "genu_session=not-a-session"}
    assert asyncio.run(_socket_status(served.ws_url, forged_cookie)) == 403
    # An admin account keeps no patient data in view; a page of another site may not use a login.
    admin = {**origin, "Cookie": served.cookie(Role.ADMIN)}
    assert asyncio.run(_socket_status(served.ws_url, admin)) == 403
    with httpx.Client(base_url=served.base_url, headers={"Cookie": admin["Cookie"]}) as client:
        assert client.get("/viser/live/").status_code == 403
    cross_site = {"Origin": "http://attacker.example", "Cookie": served.cookie(Role.CLINICIAN)}
    assert asyncio.run(_socket_status(served.ws_url, cross_site)) == 403
    assert served.views.live.server.get_clients() == {}


def test_a_signed_in_clinician_or_trainee_gets_the_page_and_the_live_socket(served: Served) -> None:
    for role in (Role.CLINICIAN, Role.TRAINEE):
        cookie = served.cookie(role)
        with httpx.Client(base_url=served.base_url, headers={"Cookie": cookie}) as client:
            page = client.get("/viser/live/")
        assert page.status_code == 200 and "<title>Viser</title>" in page.text
        assert f"<style>{VIEW_STYLE_CSS}</style></head>" in page.text  # without viser's developer chrome
        assert page.headers["content-security-policy"] == VIEW_CSP
        assert "frame-ancestors 'self'" in VIEW_CSP

        async def view(cookie: str = cookie) -> tuple[int, str | None]:
            camera = ViewerCameraMessage(
                wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.35, 1.25, 0.62), fov=1.0, near=0.01, far=100.0,
                image_height=480, image_width=640, look_at=(0.0, 0.0, 0.5), up_direction=(0.0, 0.0, 1.0),
            )  # fmt: skip
            headers = {"Origin": served.base_url, "Cookie": cookie}
            async with connect(served.ws_url, subprotocols=[PROTOCOL], additional_headers=headers,
                               max_size=None) as ws:  # fmt: skip
                await ws.send(msgspec.msgpack.encode(camera.as_serializable_dict()))
                received = 0
                with contextlib.suppress(TimeoutError):
                    while True:  # the scene (meshes, read-out) as viser sends it, until it pauses
                        message = await asyncio.wait_for(ws.recv(), 1.0)
                        received += len(message)
                await asyncio.to_thread(wait_for_clients, served.views.live.server)  # viser counts it
                return received, ws.subprotocol

        received, subprotocol = asyncio.run(view())
        assert received > 1000 and subprotocol == PROTOCOL  # the scene came back through the proxy


def test_the_replay_view_follows_who_may_see_the_session(served: Served) -> None:
    with httpx.Client(base_url=served.base_url, headers={"Cookie": served.cookie(Role.CLINICIAN)}) as client:
        assert client.get("/viser/replay/").status_code == 404  # nothing loaded yet
        assert client.get("/viser/elsewhere/").status_code == 422  # only the two views exist


def test_a_scene_listens_on_loopback_only() -> None:
    with pytest.raises(ConfigurationError, match="loopback"):
        KneeScene(_free_port(), host="0.0.0.0", start_render_thread=False)


def test_a_dot_segment_query_or_backslash_in_the_path_is_not_forwarded(served: Served) -> None:
    with httpx.Client(base_url=served.base_url, headers={"Cookie": served.cookie(Role.CLINICIAN)}) as client:
        assert client.get("/viser/live/").status_code == 200
        # Encoded so that the client sends them as they are; the route sees them decoded.
        smuggled = (
            "/viser/live/%2E%2E/%2E%2E/api/health",
            "/viser/live/a/%2E/b",
            "/viser/live/index.html%3Fx=1",
            "/viser/live/x%23y",
            "/viser/live/%5C..%5Cx",
        )
        for path in smuggled:
            assert client.get(path).status_code == 404, path
