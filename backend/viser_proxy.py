"""The 3D knee views through the backend: /viser/live/ and /viser/replay/ forward viser's page and its
WebSocket to the loopback viser servers (backend/viser_scene.py), under the console's login.

The viser servers listen on 127.0.0.1 only, so a browser on another machine of the clinic reaches the
views through this proxy alone, on the console's origin and TLS: the page (GET) needs a clinician's or
trainee's session cookie, and so does the WebSocket upgrade, which must also come from this site
(Origin). Without a login the page answers 401 and the upgrade 403, before anything is forwarded.
The replay view also needs the right to see the session it holds (a trainee: demo patients only);
an open replay socket is closed once another user loads a session its user may not see.

viser's page unpacks its code in inline scripts and WebAssembly and styles itself inline, which the
console's policy forbids; its responses carry a policy of their own (`VIEW_CSP`), still closed to
every other origin and framed by this one only. The page goes out with a style sheet that hides the
viewer's developer chrome (backend/viser_chrome.py).
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Awaitable, Callable, Coroutine
from enum import StrEnum
from typing import Any

import httpx
import websockets
from fastapi import APIRouter, HTTPException, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import Response
from websockets.asyncio.client import ClientConnection
from websockets.typing import Subprotocol

from backend.context import CARE_ROLES, CareUser, Services, User, websocket_user
from backend.session_service import visible_session
from backend.viser_chrome import styled_view_page
from backend.viser_scene import KneeScene, KneeViews

router = APIRouter(include_in_schema=False)

#: Where the console frames the views (GET /api/viser, POST /api/sessions/{id}/replay answer these).
LIVE_VIEW_PATH = "/viser/live/"
REPLAY_VIEW_PATH = "/viser/replay/"

#: The views' policy: viser's own code (inline, WebAssembly) and styles, connections and images from
#: this origin only, framed by the console alone.
VIEW_CSP = (
    "default-src 'self'; script-src 'self' 'unsafe-inline' 'wasm-unsafe-eval';"
    " style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; font-src 'self' data:;"
    " connect-src 'self' data: blob:; worker-src 'self' blob:; frame-ancestors 'self';"
    " object-src 'none'; base-uri 'self'; form-action 'none'"
)
#: Headers of viser's answer passed on to the browser (the rest is hop-by-hop or the backend's own).
_PASSED_HEADERS = ("content-type", "content-encoding")
#: How often an open replay socket checks that its user may still see the session the scene holds.
REPLAY_WATCH_PERIOD_S = 0.5
#: viser sends whole scenes (meshes) in one message; its own server accepts up to 50 MB.
_MAX_MESSAGE_BYTES = 50 * 1024 * 1024


class ViewName(StrEnum):
    LIVE = "live"
    REPLAY = "replay"


def _scene(svc: Services, user: User, view: ViewName) -> KneeScene:
    """The scene behind `view` if this user may see it; HTTPException otherwise."""
    views = svc.extras.get("knee_views")
    if not isinstance(views, KneeViews):
        raise HTTPException(status_code=503, detail="3D view not running")
    if view is ViewName.LIVE:
        return views.live
    scene = views.current_replay()
    if scene is None or views.replay_session_id is None:
        raise HTTPException(status_code=404, detail="no session loaded for the 3D replay")
    visible_session(svc, user, views.replay_session_id)
    return scene


def _check_forwarded_path(path: str) -> None:
    """Only a plain path under the view's own root goes to viser: no dot segments, no query or
    fragment smuggled in a decoded path, no backslash."""
    segments = path.split("/")
    if any(part in (".", "..") for part in segments) or any(c in path for c in "?#\\"):
        raise HTTPException(status_code=404, detail="no such file in the 3D view")


@router.get("/viser/{view}")
@router.get("/viser/{view}/{path:path}")
async def view_http(view: ViewName, request: Request, user: CareUser, path: str = "") -> Response:
    svc: Services = request.app.state.services
    scene = _scene(svc, user, view)
    _check_forwarded_path(path)
    headers = {"accept-encoding": request.headers.get("accept-encoding", "identity")}
    async with (
        httpx.AsyncClient(timeout=10.0) as client,
        client.stream("GET", scene.url + path, headers=headers) as answer,
    ):
        body = b"".join([part async for part in answer.aiter_raw()])  # as encoded (gzip) by viser
    passed = {name: answer.headers[name] for name in _PASSED_HEADERS if name in answer.headers}
    if answer.status_code == 200 and passed.get("content-type", "").startswith("text/html"):
        # The page itself: with the style sheet that hides viser's developer chrome (off the loop: ~30 ms).
        encoding = passed.get("content-encoding", "identity")
        body = await asyncio.to_thread(styled_view_page, body, encoding)
    passed["content-security-policy"] = VIEW_CSP
    passed["cache-control"] = "no-store"
    return Response(body, status_code=answer.status_code, headers=passed)


# viser's page opens its socket at the page's path without the trailing slash.
@router.websocket("/viser/{view}")
@router.websocket("/viser/{view}/{path:path}")
async def view_socket(websocket: WebSocket, view: ViewName, path: str = "") -> None:
    svc: Services = websocket.app.state.services
    try:
        user = websocket_user(websocket)
        if user.role not in CARE_ROLES:
            raise HTTPException(status_code=403, detail=f"role {user.role.value!r} may not see the 3D view")
        scene = _scene(svc, user, view)
    except HTTPException:
        await websocket.close(code=1008)  # before accept: the upgrade is refused with 403
        return
    asked = websocket.headers.get("sec-websocket-protocol", "").split(",")
    offered = [Subprotocol(p.strip()) for p in asked if p.strip()]
    try:
        upstream = await websockets.connect(
            "ws://" + scene.url.removeprefix("http://"),
            subprotocols=offered or None,
            max_size=_MAX_MESSAGE_BYTES,
            compression=None,
            open_timeout=10.0,
        )
    except (OSError, websockets.WebSocketException, TimeoutError):
        await websocket.close(code=1011)
        return
    async with upstream:
        await websocket.accept(subprotocol=upstream.subprotocol)
        if view is ViewName.REPLAY:
            await _pump_both(websocket, upstream, _while_replay_visible(svc, user), _replay_gate(svc, user))
        else:
            await _pump_both(websocket, upstream)


def _replay_gate(svc: Services, user: User) -> Callable[[], bool]:
    """Asked before each message to the browser: False once the replay holds a session this user
    may not see, so not one of its messages goes out (the watch below closes idle sockets too)."""
    views = svc.extras["knee_views"]
    held = [views.replay_session_id]

    def may_send() -> bool:
        now = views.replay_session_id
        if now == held[0]:
            return True
        try:
            visible_session(svc, user, now)
        except HTTPException:
            return False
        held[0] = now
        return True

    return may_send


async def _while_replay_visible(svc: Services, user: User) -> None:
    """Returns once the replay scene holds a session this user may not see (another user loaded
    it): the socket opened for the previous one is then closed."""
    views = svc.extras["knee_views"]
    held = views.replay_session_id
    while True:
        await asyncio.sleep(REPLAY_WATCH_PERIOD_S)
        now = views.replay_session_id
        if now == held:
            continue
        try:
            visible_session(svc, user, now)
        except HTTPException:
            return
        held = now


async def _pump_both(
    browser: WebSocket,
    upstream: ClientConnection,
    watch: Coroutine[Any, Any, None] | None = None,
    may_send: Callable[[], bool] | None = None,
) -> None:
    """Forward messages both ways until either side closes (or `watch` returns); then close both."""

    async def to_upstream() -> None:
        while True:
            message = await browser.receive()
            if message["type"] == "websocket.disconnect":
                return
            data = message.get("bytes")
            await upstream.send(data if data is not None else message.get("text", ""))

    async def to_browser() -> None:
        async for data in upstream:
            if may_send is not None and not may_send():
                return
            if isinstance(data, bytes):
                await browser.send_bytes(data)
            else:
                await browser.send_text(data)

    tasks = [asyncio.create_task(_quietly(to_upstream)), asyncio.create_task(_quietly(to_browser))]
    if watch is not None:
        tasks.append(asyncio.create_task(watch))
    _, pending = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    for task in pending:
        task.cancel()
    for task in pending:
        with contextlib.suppress(asyncio.CancelledError):
            await task
    with contextlib.suppress(RuntimeError, WebSocketDisconnect):
        await browser.close()


async def _quietly(pump: Callable[[], Awaitable[None]]) -> None:
    # A side that goes away ends its pump; that is how a view is closed, not an error.
    with contextlib.suppress(WebSocketDisconnect, websockets.ConnectionClosed, RuntimeError):
        await pump()
