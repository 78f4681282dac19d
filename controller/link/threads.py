"""The link's two threads: `LinkWorker` (command and telemetry sockets) and `EstopListener` (the
emergency-stop socket), so that the tick never does socket I/O. Their state is the LinkServer's."""

from __future__ import annotations

import contextlib
import logging
import threading
from typing import TYPE_CHECKING

import zmq

from controller.link import codec

if TYPE_CHECKING:
    from controller.link.server import LinkServer

log = logging.getLogger("controller.link.server")

#: How often the link thread looks at its closing flag when nothing arrives, ms.
_IDLE_POLL_MS = 50


def _split_envelope(frames: list[bytes]) -> tuple[list[bytes], list[bytes]]:
    """ROUTER frames -> (routing envelope incl. the empty delimiter of REQ peers, body frames)."""
    if not frames:
        return [], []
    envelope = [frames[0]]
    body = frames[1:]
    if body and body[0] == b"":
        envelope.append(b"")
        body = body[1:]
    return envelope, body


class EstopListener(threading.Thread):
    """Receives on the emergency-stop socket and stops the device without waiting for the tick."""

    def __init__(self, socket: zmq.Socket[bytes], server: LinkServer) -> None:
        super().__init__(name="genu-estop", daemon=True)
        self._socket = socket
        self._server = server
        self._closing = threading.Event()

    def run(self) -> None:
        socket = self._socket
        try:
            while not self._closing.is_set():
                if not socket.poll(50, zmq.POLLIN):
                    continue
                while True:
                    try:
                        frames = socket.recv_multipart(zmq.NOBLOCK)
                    except zmq.Again:
                        break
                    self._answer(frames)
        except zmq.ZMQError as exc:
            if not self._closing.is_set():
                log.error("estop socket failed: %s", exc)
        finally:
            socket.close(linger=0)

    def _answer(self, frames: list[bytes]) -> None:
        envelope, body = _split_envelope(frames)
        raw = body[-1] if body else b""
        reason = codec.decode_estop_reason(raw)
        reply = self._server.trigger_estop(reason, source="estop socket")
        if envelope:
            # a requester that is gone gets no acknowledgement; the stop itself already happened
            with contextlib.suppress(zmq.ZMQError):
                self._socket.send_multipart([*envelope, codec.encode_reply(None, reply)], zmq.NOBLOCK)

    def close(self) -> None:
        self._closing.set()


class LinkWorker(threading.Thread):
    """The link thread: command socket and telemetry socket, so that the tick never does socket I/O.

    It sleeps in zmq's poll (the interpreter lock released) on the command socket and on a wake-up
    pipe the loop thread writes one byte to when it queued a reply or a batch.
    """

    def __init__(self, server: LinkServer) -> None:
        super().__init__(name="genu-link", daemon=True)
        self._server = server
        self.closing = threading.Event()

    def run(self) -> None:
        server = self._server
        command = server._command
        poller = zmq.Poller()
        poller.register(command, zmq.POLLIN)
        poller.register(server._wake_read, zmq.POLLIN)
        while True:
            try:
                events = dict(poller.poll(_IDLE_POLL_MS))
                if server._wake_read in events:
                    server._drain_wake()
                server._send_outgoing()
                if command in events:
                    server._receive_commands()
                if self.closing.is_set():
                    server._send_outgoing()  # what the loop handed over before close() goes out
                    return
            except zmq.ZMQError as exc:
                if self.closing.is_set():
                    return
                log.error("link thread: %s", exc)
                self.closing.wait(0.01)
            except Exception:  # a bug here must not end the link: the console would lose the device
                log.exception("link thread failed; it carries on")
                self.closing.wait(0.01)
