"""Backend side of the link: command requests and the emergency stop.

Requests use a REQ socket in the "lazy pirate" pattern: one request at a time, a timeout, and
after a timeout the socket is closed and a new one connected, so a lost reply never wedges the
link. Requests are not retried automatically (ENABLE twice is not the same as once); the caller
gets a refusal saying the controller did not answer. The emergency stop uses its own socket and
its own lock, so it never waits behind a command, and it is retried (a stop is idempotent).

Thread-safety: `request()` and `estop()` may be called from any thread (each is serialised by its
own lock); an asyncio caller should run them in a worker thread (e.g. `anyio.to_thread.run_sync`).
"""

from __future__ import annotations

import itertools
import math
import threading
from typing import Any

import zmq

from controller.contract.errors import CommandRejected
from controller.contract.messages import CommandKind, Reply
from controller.link import codec
from controller.link.endpoints import LinkEndpoints
from controller.link.keys import LinkKeys, load_keys
from controller.settings import ControllerSettings

MAX_TIMEOUT_S = 60.0


def _check_timeout(timeout_s: float) -> int:
    if not (math.isfinite(timeout_s) and 0.0 < timeout_s <= MAX_TIMEOUT_S):
        raise ValueError(f"timeout_s={timeout_s!r} must lie in (0, {MAX_TIMEOUT_S}] s")
    return max(1, round(timeout_s * 1000.0))


class _LazyPirate:
    """One REQ socket that is thrown away and replaced after every timeout."""

    def __init__(self, ctx: zmq.Context[zmq.Socket[bytes]], endpoint: str, keys: LinkKeys) -> None:
        self._ctx = ctx
        self.endpoint = endpoint
        self._keys = keys
        self._socket: zmq.Socket[bytes] | None = None
        self.lock = threading.Lock()
        self.resets = 0

    def _connected(self) -> zmq.Socket[bytes]:
        if self._socket is None:
            sock = self._ctx.socket(zmq.REQ)
            sock.setsockopt(zmq.LINGER, 0)
            self._keys.connect(sock)
            sock.connect(self.endpoint)
            self._socket = sock
        return self._socket

    def exchange(self, message: bytes, timeout_ms: int) -> bytes | None:
        """Send and wait for the answer; None (and a fresh socket next time) after a timeout."""
        sock = self._connected()
        try:
            sock.send(message, zmq.NOBLOCK)
            if sock.poll(timeout_ms, zmq.POLLIN):
                return sock.recv(zmq.NOBLOCK)
        except zmq.ZMQError:
            pass
        self.reset()
        return None

    def reset(self, *, counted: bool = True) -> None:
        if self._socket is not None:
            self._socket.close(linger=0)
            self._socket = None
            self.resets += int(counted)


class LinkClient:
    """The backend's end of the command and estop sockets (connect side)."""

    def __init__(
        self,
        endpoints: LinkEndpoints,
        *,
        context: zmq.Context[zmq.Socket[bytes]] | None = None,
        keys: LinkKeys | None = None,
    ) -> None:
        self.endpoints = endpoints
        self.keys = keys if keys is not None else load_keys()
        # The process-wide context by default, never terminated here: a private context that became
        # garbage with a socket still open would block the collector (and so a tick) in term().
        self._own_context = False
        self._ctx: zmq.Context[zmq.Socket[bytes]] = context if context is not None else zmq.Context.instance()
        self._commands = _LazyPirate(self._ctx, endpoints.command, self.keys)
        self._estop = _LazyPirate(self._ctx, endpoints.estop, self.keys)
        self._ids = itertools.count(1)
        self._closed = False

    @classmethod
    def from_settings(cls, settings: ControllerSettings) -> LinkClient:
        return cls(LinkEndpoints.from_settings(settings))

    @property
    def resets(self) -> int:
        """How many times a socket was replaced after a timeout (both sockets)."""
        return self._commands.resets + self._estop.resets

    def request(self, kind: CommandKind, args: dict[str, Any] | None = None, timeout_s: float = 1.0) -> Reply:
        """Send one command and wait for its reply; a refusal with a reason on timeout or bad input."""
        if not isinstance(kind, CommandKind):
            raise TypeError(f"kind must be a CommandKind, not {type(kind).__name__}")
        timeout_ms = _check_timeout(timeout_s)
        payload = {} if args is None else args
        try:
            if not isinstance(payload, dict):
                raise CommandRejected(f"args: must be a map, not {type(payload).__name__}", field="args")
            codec.check_plain(payload, "args")
        except CommandRejected as exc:
            return Reply.refuse(exc.reason, field=exc.field)
        request_id = next(self._ids)
        try:
            message = codec.encode_request(request_id, kind, payload)
        except (ValueError, TypeError, OverflowError) as exc:  # e.g. a string that is not valid UTF-8
            return Reply.refuse(f"args: cannot be encoded ({exc})", field="args")
        with self._commands.lock:
            if self._closed:
                return Reply.refuse("the link is closed")
            raw = self._commands.exchange(message, timeout_ms)
        if raw is None:
            return Reply.refuse(f"no reply from the controller within {timeout_s:g} s", timeout=True)
        reply_id, reply = codec.decode_reply(raw)
        if reply_id is not None and reply_id != request_id:
            return Reply.refuse(f"reply to request {reply_id} received for request {request_id}")
        return reply

    def estop(self, reason: str, timeout_s: float = 0.5, attempts: int = 3) -> Reply:
        """Emergency stop on the dedicated socket; retried up to `attempts` times within timeout_s each."""
        timeout_ms = _check_timeout(timeout_s)
        if attempts < 1:
            raise ValueError(f"attempts={attempts} must be at least 1")
        message = codec.encode_estop(str(reason)[:200])
        with self._estop.lock:
            if self._closed:
                return Reply.refuse("the link is closed")
            for _ in range(attempts):
                raw = self._estop.exchange(message, timeout_ms)
                if raw is not None:
                    return codec.decode_reply(raw)[1]
        return Reply.refuse(
            f"the controller did not acknowledge the emergency stop ({attempts} × {timeout_s:g} s)",
            timeout=True,
        )

    def close(self) -> None:
        with self._commands.lock, self._estop.lock:
            self._closed = True
            self._commands.reset(counted=False)
            self._estop.reset(counted=False)
        if self._own_context:
            self._ctx.term()

    def __enter__(self) -> LinkClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
