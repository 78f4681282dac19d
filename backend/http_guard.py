"""What every HTTP answer of the backend carries, and what every request must respect.

- Security headers on every response: a Content-Security-Policy that the console and the embedded
  3D view pass (scripts, styles, connections and frames from this origin only, framed only by this
  origin; the 3D view's own pages, proxied from viser, carry their own policy, backend/viser_proxy.py),
  nosniff, no referrer to other sites,
  and HSTS when served over TLS.
- A request body limit (`max_request_body_bytes`): a larger body is refused with 413 before any
  handler parses it, whether its length is announced or not.
- 405 with an Allow header for a method a route under /api does not have (the console's catch-all
  route would otherwise answer it as an unknown page).

A pure ASGI middleware: streamed exports and the live WebSocket pass through untouched.
"""

from __future__ import annotations

import json
import re
from collections.abc import Awaitable, Callable, Iterable, MutableMapping
from typing import Any

from starlette.exceptions import HTTPException

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

#: The console's policy; `{frames}` lists the 3D view's origins beside 'self'.
CSP_TEMPLATE = (
    "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:;"
    " font-src 'self'; connect-src 'self'; frame-src 'self'{frames}; frame-ancestors 'self';"
    " object-src 'none'; base-uri 'self'; form-action 'self'"
)
HSTS = "max-age=31536000"
_HTTP_METHODS = frozenset({"GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS"})


class BodyTooLarge(HTTPException):
    """A request body beyond the limit, found while it streams in (an HTTPException, so that FastAPI's
    body parsing passes it on as the 413 it is instead of a generic 400)."""

    def __init__(self, detail: str) -> None:
        super().__init__(status_code=413, detail=detail)


def security_headers(frame_origins: Iterable[str], tls: bool) -> list[tuple[bytes, bytes]]:
    frames = "".join(f" {origin}" for origin in frame_origins)
    headers = [
        (b"content-security-policy", CSP_TEMPLATE.format(frames=frames).encode("latin-1")),
        (b"x-content-type-options", b"nosniff"),
        (b"x-frame-options", b"SAMEORIGIN"),
        (b"referrer-policy", b"same-origin"),
        (b"cross-origin-opener-policy", b"same-origin"),
        (b"permissions-policy", b"camera=(), microphone=(), geolocation=()"),
    ]
    if tls:
        headers.append((b"strict-transport-security", HSTS.encode("ascii")))
    return headers


class MethodTable:
    """The methods of each /api path, read once from the app's OpenAPI schema (the public list of
    its operations; the router's internals are not an interface)."""

    def __init__(self, openapi: Callable[[], dict[str, Any]]) -> None:
        self._openapi = openapi
        self._table: list[tuple[re.Pattern[str], frozenset[str]]] | None = None

    def allowed(self, path: str) -> frozenset[str]:
        if self._table is None:
            table = []
            for template, operations in self._openapi().get("paths", {}).items():
                if not template.startswith("/api"):
                    continue
                source = re.sub(r"\\\{[^}]+\\\}", "[^/]+", re.escape(template))
                methods = frozenset(m.upper() for m in operations if m.upper() in _HTTP_METHODS)
                table.append((re.compile(f"^{source}$"), methods))
            self._table = table
        found: set[str] = set()
        for pattern, methods in self._table:
            if pattern.match(path):
                found |= methods
        if "GET" in found:
            found.add("HEAD")
        return frozenset(found)


async def _answer(send: Send, status: int, detail: str, headers: list[tuple[bytes, bytes]]) -> None:
    body = json.dumps({"detail": detail}).encode("utf-8")
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode("ascii")),
                *headers,
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


class HttpGuard:
    def __init__(
        self,
        app: ASGIApp,
        *,
        openapi: Callable[[], dict[str, Any]],
        frame_origins: Iterable[str],
        tls: bool,
        max_body_bytes: int,
    ) -> None:
        self.app = app
        self._methods = MethodTable(openapi)
        self._headers = security_headers(frame_origins, tls)
        self._max_body_bytes = max_body_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        extra = self._headers

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                present = {name.lower() for name, _ in message.get("headers", [])}
                message["headers"] = [
                    *message.get("headers", []),
                    *(h for h in extra if h[0] not in present),
                ]
            await send(message)

        if scope["path"].startswith("/api/") or scope["path"] == "/api":
            methods = self._methods.allowed(scope["path"])
            method = scope["method"]
            if methods and method not in methods:
                allow = ", ".join(sorted(methods))
                await _answer(
                    send_with_headers,
                    405,
                    f"method {method} not allowed here (allowed: {allow})",
                    [(b"allow", allow.encode("ascii"))],
                )
                return
        announced = dict(scope.get("headers", [])).get(b"content-length")
        if announced is not None and announced.isdigit() and int(announced) > self._max_body_bytes:
            await _answer(send_with_headers, 413, self._too_large(), [])
            return
        received = 0
        started = False

        async def limited_receive() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self._max_body_bytes:
                    raise BodyTooLarge(self._too_large())
            return message

        async def tracking_send(message: Message) -> None:
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send_with_headers(message)

        try:
            await self.app(scope, limited_receive, tracking_send)
        except BodyTooLarge as exc:
            if started:
                raise
            await _answer(send_with_headers, 413, str(exc.detail), [])

    def _too_large(self) -> str:
        return f"request body over the limit of {self._max_body_bytes} bytes (max_request_body_bytes)"
