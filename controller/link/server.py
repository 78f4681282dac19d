"""Controller side of the link: command RPC, emergency stop and telemetry, polled from the tick.

`LinkServer.poll(handler)` is called once per tick and never blocks: it first handles every
emergency stop that arrived, then at most `max_commands_per_poll` command requests. A malformed
request (garbage bytes, wrong types, unknown command, missing or extra fields, non-finite numbers)
is answered with a refusal naming the problem; nothing raises out of `poll()`.

The emergency stop has its own socket, owned by a small background thread (`EstopListener`) so
that it works even while the tick is busy or stuck: the thread sets a thread-safe flag, calls the
registered `on_estop` callback at once (meant to command the drive's quick stop directly, e.g. the
CiA 402 quick-stop controlword), acknowledges, and queues the stop for the next `poll()`, which
passes it to the handler before any command so the controller's state machine records the fault.
Any message on that socket stops the device, readable or not: an unreadable stop request is still a
stop request.

Thread-safety: `poll`, `publish`, `flush`, `replay` and `close` belong to the loop thread.
`estop_requested`, `estop_reason`, `trigger_estop` and `on_estop` may be used from any thread; the
`on_estop` callback runs in the estop thread (or in the caller of `trigger_estop`) and must
therefore itself be thread-safe (python-can's `Bus.send` is).
"""

from __future__ import annotations

import collections
import contextlib
import logging
import secrets
import threading
from collections.abc import Callable
from typing import Any

import zmq

from controller.errors import CommandRejected, ConfigurationError, GenuError
from controller.link import codec
from controller.link.endpoints import SETTING_OF, LinkEndpoints
from controller.link.messages import CommandKind, Reply, TelemetrySample
from controller.link.ring import DEFAULT_CAPACITY, TelemetryRing
from controller.settings import ControllerSettings

log = logging.getLogger(__name__)

#: What the controller does with a command: accept or refuse it, with a reason.
CommandHandler = Callable[[CommandKind, dict[str, Any]], Reply]
#: Called with the stop's reason as soon as an emergency stop arrives, from the estop thread.
EstopCallback = Callable[[str], None]

#: Rows per REPLAY reply: about 75 kB, a fraction of a millisecond to assemble in the tick.
REPLAY_CHUNK_ROWS = 500
#: Longest a telemetry sample waits in the controller for its batch: one tick at 200 Hz, so the
#: console's latency target (issue 8: p95 <= 50 ms from tick to chart) is not spent here.
DEFAULT_MAX_BATCH_AGE_S = 0.005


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


class LinkServer:
    """The controller's end of the link (bind side of all three sockets)."""

    def __init__(
        self,
        endpoints: LinkEndpoints,
        *,
        on_estop: EstopCallback | None = None,
        ring_capacity: int = DEFAULT_CAPACITY,
        batch_samples: int = 8,
        max_batch_age_s: float = DEFAULT_MAX_BATCH_AGE_S,
        max_commands_per_poll: int = 4,
        telemetry_hwm_messages: int = 2000,
        context: zmq.Context[zmq.Socket[bytes]] | None = None,
    ) -> None:
        if not 1 <= batch_samples <= 100:
            raise ValueError(f"batch_samples={batch_samples} must lie in [1, 100]")
        if not 0.0 <= max_batch_age_s <= 1.0:  # also refuses NaN
            raise ValueError(f"max_batch_age_s={max_batch_age_s} must lie in [0, 1] s")
        if not 1 <= max_commands_per_poll <= 100:
            raise ValueError(f"max_commands_per_poll={max_commands_per_poll} must lie in [1, 100]")
        # A private context, terminated by close(): the bound ports are released when close() returns,
        # so a restarted server can bind them again at once. (The clients share the process-wide one.)
        self._own_context = context is None
        self._ctx: zmq.Context[zmq.Socket[bytes]] = context if context is not None else zmq.Context()
        self.on_estop = on_estop
        self.batch_samples = batch_samples
        self.max_batch_age_s = max_batch_age_s
        self.max_commands_per_poll = max_commands_per_poll
        self.ring = TelemetryRing(ring_capacity)
        #: Identifies this run of the controller on the telemetry stream and in REPLAY replies.
        self.stream_id = secrets.randbits(62)
        self._pending: list[bytes] = []
        self._pending_first_seq = -1
        self._pending_first_t_s = 0.0
        self._estop_event = threading.Event()
        self._estop_lock = threading.Lock()
        self._estop_reason = ""
        self._estop_queue: collections.deque[tuple[str, bool]] = collections.deque(maxlen=64)
        self.dropped_messages = 0
        self._closed = False

        self._command = self._ctx.socket(zmq.ROUTER)
        self._telemetry = self._ctx.socket(zmq.PUB)
        estop = self._ctx.socket(zmq.ROUTER)
        try:
            for sock in (self._command, estop):
                sock.setsockopt(zmq.LINGER, 0)
                sock.setsockopt(zmq.MAXMSGSIZE, codec.MAX_MESSAGE_BYTES)
                sock.setsockopt(zmq.RCVHWM, 100)
            self._telemetry.setsockopt(zmq.LINGER, 0)
            self._telemetry.setsockopt(zmq.SNDHWM, telemetry_hwm_messages)
            for name, sock in (("command", self._command), ("telemetry", self._telemetry), ("estop", estop)):
                endpoint = getattr(endpoints, name)
                try:
                    sock.bind(endpoint)
                except zmq.ZMQError as exc:
                    raise ConfigurationError(f"{SETTING_OF[name]}={endpoint!r}: cannot bind ({exc})") from exc
            self.endpoints = LinkEndpoints(
                command=self._last_endpoint(self._command),
                telemetry=self._last_endpoint(self._telemetry),
                estop=self._last_endpoint(estop),
            )
        except (zmq.ZMQError, ConfigurationError):
            for sock in (self._command, self._telemetry, estop):
                sock.close(linger=0)
            if self._own_context:
                self._ctx.term()
            raise
        self._listener = EstopListener(estop, self)
        self._listener.start()

    @property
    def threads(self) -> tuple[threading.Thread, ...]:
        """The server's own Python threads (the estop listener), to run at real-time priority."""
        return (self._listener,)

    @classmethod
    def from_settings(cls, settings: ControllerSettings, **options: Any) -> LinkServer:
        return cls(LinkEndpoints.from_settings(settings), **options)

    @staticmethod
    def _last_endpoint(sock: zmq.Socket[bytes]) -> str:
        value = sock.getsockopt(zmq.LAST_ENDPOINT)
        return value.decode() if isinstance(value, bytes) else str(value)

    # -- emergency stop (any thread) ---------------------------------------------------------------

    @property
    def estop_requested(self) -> bool:
        return self._estop_event.is_set()

    @property
    def estop_reason(self) -> str:
        with self._estop_lock:
            return self._estop_reason

    def clear_estop(self) -> None:
        """Forget a handled stop (the controller calls this on an accepted RESET_FAULT)."""
        with self._estop_lock:
            self._estop_event.clear()
            self._estop_reason = ""

    def trigger_estop(self, reason: str, *, source: str = "local", queue: bool = True) -> Reply:
        """Raise the flag, call `on_estop` now, and queue the stop for the handler's next poll().

        The queued ESTOP says whether `on_estop` already applied it (`applied`), so that the
        handler records the stop once and applies it itself only when the callback did not."""
        with self._estop_lock:
            if not self._estop_event.is_set():
                self._estop_reason = reason
            self._estop_event.set()
        callback = self.on_estop
        reply = Reply.accept(stopped=callback is not None, reason=reason)
        if callback is not None:
            try:
                callback(reason)
            except Exception as exc:  # the stop is still flagged and queued for the loop
                log.exception("quick-stop callback failed for estop from %s", source)
                reply = Reply.refuse(f"quick stop could not be commanded at once: {exc}; the loop will stop")
        if queue:
            self._estop_queue.append((reason, reply.ok and callback is not None))
        if reply.ok:
            log.warning("emergency stop from %s: %s", source, reason)
        return reply

    # -- commands (loop thread) --------------------------------------------------------------------

    def poll(self, handler: CommandHandler) -> int:
        """Handle pending stops, then at most `max_commands_per_poll` commands; never blocks or raises."""
        if self._closed:
            return 0
        handled = self._drain_estops(handler)
        command = self._command
        for _ in range(self.max_commands_per_poll):
            handled += self._drain_estops(handler)  # a stop that came in meanwhile goes first
            # checking the event mask first avoids raising zmq.Again on every idle tick
            events = command.getsockopt(zmq.EVENTS)
            if not (isinstance(events, int) and events & zmq.POLLIN):
                break
            try:
                frames = command.recv_multipart(zmq.NOBLOCK)
            except zmq.Again:
                break
            except zmq.ZMQError as exc:
                log.error("command socket receive failed: %s", exc)
                break
            envelope, body = _split_envelope(frames)
            request_id, reply = self._answer(body, handler)
            handled += 1
            if not envelope:
                continue
            try:
                self._command.send_multipart([*envelope, codec.encode_reply(request_id, reply)], zmq.NOBLOCK)
            except zmq.ZMQError:
                self.dropped_messages += 1  # requester gone or too slow; it will time out and retry
        return handled

    def _drain_estops(self, handler: CommandHandler) -> int:
        handled = 0
        while self._estop_queue:
            reason, applied = self._estop_queue.popleft()
            args = {"reason": reason, "source": "estop", "applied": applied}
            reply = self._dispatch(handler, CommandKind.ESTOP, args)
            if not reply.ok:
                log.error("the controller refused an emergency stop: %s", reply.reason)
            handled += 1
        return handled

    def _answer(self, body: list[bytes], handler: CommandHandler) -> tuple[int | None, Reply]:
        if len(body) != 1:
            return None, Reply.refuse(f"a command is one message frame, got {len(body)}")
        raw = body[0]
        try:
            request_id, kind, args = codec.decode_request(raw)
        except CommandRejected as exc:
            return codec.peek_request_id(raw), Reply.refuse(exc.reason, field=exc.field)
        if kind is CommandKind.ESTOP:
            reason = args.get("reason")
            text = reason[:200] if isinstance(reason, str) and reason else "emergency stop"
            stop_reply = self.trigger_estop(text, source="command socket", queue=False)  # handled below
            applied = stop_reply.ok and stop_reply.data.get("stopped") is True
            reply = self._dispatch(handler, kind, {"reason": text, "source": "command", "applied": applied})
            return request_id, reply if stop_reply.ok else stop_reply
        if kind is CommandKind.REPLAY:
            return request_id, self._replay_reply(args)
        return request_id, self._dispatch(handler, kind, args)

    @staticmethod
    def _dispatch(handler: CommandHandler, kind: CommandKind, args: dict[str, Any]) -> Reply:
        try:
            reply = handler(kind, args)
        except CommandRejected as exc:
            return Reply.refuse(exc.reason, field=exc.field)
        except GenuError as exc:
            return Reply.refuse(f"{type(exc).__name__}: {exc}")
        except Exception as exc:  # a bug must not take the loop down; it is logged with its traceback
            log.exception("command handler failed on %s", kind.value)
            return Reply.refuse(f"internal error in the controller on {kind.value}: {type(exc).__name__}")
        if not isinstance(reply, Reply):
            log.error("command handler returned %r for %s", type(reply).__name__, kind.value)
            return Reply.refuse(f"internal error in the controller on {kind.value}: no reply")
        return reply

    # -- telemetry (loop thread) -------------------------------------------------------------------

    def publish(self, sample: TelemetrySample) -> None:
        """Keep the sample for replay and send it, batched by age and by count.

        The batch goes out as soon as its oldest sample is `max_batch_age_s` old by the tick clock
        (`t_s`; half a tick early, so float rounding never holds it one tick more) or holds
        `batch_samples`: at 200 Hz with the default 5 ms a sample waits at most one tick, at 1 kHz
        six samples go in one message. A clock that went backwards (a restarted loop) sends at once.

        Raises ValueError if `sample.seq` does not increase: sequence numbers are the recorder's
        only way to detect loss.
        """
        packed = codec.pack_row(sample)
        self.ring.append(sample.seq, packed)
        pending = self._pending
        if not pending:
            self._pending_first_seq = sample.seq
            self._pending_first_t_s = sample.t_s
        pending.append(packed)
        age_s = sample.t_s - self._pending_first_t_s + 5e-7 * sample.period_us
        if len(pending) >= self.batch_samples or not 0.0 <= age_s < self.max_batch_age_s:
            self.flush()

    def flush(self) -> None:
        """Send the samples not yet sent (PUB never blocks: a slow subscriber loses, then replays)."""
        if not self._pending:
            return
        message = codec.batch_message(self.stream_id, self._pending_first_seq, self._pending)
        self._pending = []
        try:
            self._telemetry.send(message, zmq.NOBLOCK)
        except zmq.ZMQError:
            self.dropped_messages += 1

    def replay(self, from_seq: int, to_seq: int) -> list[TelemetrySample]:
        """Samples from_seq..to_seq (inclusive) still in the ring buffer."""
        rows: list[bytes] = []
        seq = from_seq
        while seq <= to_seq:
            chunk, seq = self.ring.rows(seq, to_seq, REPLAY_CHUNK_ROWS)
            rows.extend(chunk)
        return codec.decode_rows(b"".join(rows))

    def _replay_reply(self, args: dict[str, Any]) -> Reply:
        from_seq = args.get("from_seq")
        to_seq = args.get("to_seq")
        for name, value in (("from_seq", from_seq), ("to_seq", to_seq)):
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                return Reply.refuse(f"{name}: must be a non-negative integer", field=name)
        assert isinstance(from_seq, int) and isinstance(to_seq, int)
        if to_seq < from_seq:
            return Reply.refuse(f"to_seq={to_seq} must not be below from_seq={from_seq}", field="to_seq")
        rows, next_seq = self.ring.rows(from_seq, to_seq, REPLAY_CHUNK_ROWS)
        return Reply.accept(
            stream_id=self.stream_id,
            from_seq=from_seq,
            to_seq=to_seq,
            next_seq=next_seq,
            oldest_seq=self.ring.oldest_seq,
            newest_seq=self.ring.newest_seq,
            count=len(rows),
            packed_rows=b"".join(rows),
        )

    # -- life cycle --------------------------------------------------------------------------------

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.flush()
        self._listener.close()
        self._listener.join(timeout=2.0)
        self._command.close(linger=0)
        self._telemetry.close(linger=0)
        if self._own_context:
            self._ctx.term()

    def __enter__(self) -> LinkServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
