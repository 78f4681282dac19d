"""Controller side of the link: command RPC, emergency stop and telemetry, kept off the tick.

A link thread (`LinkWorker`) owns the command and telemetry sockets, an estop thread
(`EstopListener`) the emergency-stop socket; the tick only calls `LinkServer.poll`, which never
blocks, and `publish`. Threads, ordering and what each may call: docs/architecture.md, "The link".
"""

from __future__ import annotations

import collections
import contextlib
import logging
import os
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import zmq

from controller.contract.errors import CommandRejected, ConfigurationError, GenuError
from controller.contract.messages import CommandKind, Reply, TelemetrySample
from controller.link import codec
from controller.link.endpoints import SETTING_OF, LinkEndpoints
from controller.link.keys import LinkKeys, load_keys
from controller.link.ring import DEFAULT_CAPACITY, TelemetryRing
from controller.link.threads import EstopListener, LinkWorker, _split_envelope
from controller.settings import ControllerSettings

log = logging.getLogger(__name__)

#: What the controller does with a command: accept or refuse it, with a reason.
CommandHandler = Callable[[CommandKind, dict[str, Any]], Reply]
#: Called with the stop's reason as soon as an emergency stop arrives, from the estop thread.
EstopCallback = Callable[[str], None]

#: Rows per REPLAY reply: about 75 kB, a fraction of a millisecond to assemble in the link thread.
REPLAY_CHUNK_ROWS = 500
#: Commands the link thread holds for the tick at most; further ones are refused (a stuck tick).
INBOX_LIMIT = 256

#: Longest a telemetry sample waits in the controller for its batch: less than a tick at 200 Hz, so
#: there every sample leaves at once (the console shows every other one: a batch of two delayed the
#: shown one by a whole tick, 5 ms of the console's 50 ms budget, issue 8); at 1 kHz three samples
#: share a message. Sending costs the link thread, not the tick.
DEFAULT_MAX_BATCH_AGE_S = 0.002


@dataclass(frozen=True, slots=True)
class _Request:
    """A parsed command waiting for the tick: where its reply goes and, for an ESTOP the link
    thread already answered for, the refusal to send instead of the handler's reply."""

    envelope: list[bytes]
    request_id: int
    kind: CommandKind
    args: dict[str, Any]
    override: Reply | None = None


#: A reply the tick queued for the link thread to send: (envelope, request id, reply).
_Outgoing = tuple[list[bytes], int | None, Reply]
#: A telemetry batch the tick handed over: its samples, oldest first.
_Batch = list[TelemetrySample]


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
        keys: LinkKeys | None = None,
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
        #: Packed rows of the last samples, for REPLAY; only the link thread touches it.
        self.ring = TelemetryRing(ring_capacity)
        #: Identifies this run of the controller on the telemetry stream and in REPLAY replies.
        self.stream_id = secrets.randbits(62)
        # Loop thread -> link thread. deque appends and pops are atomic, so one producer and one
        # consumer need no lock; the pipe only wakes the link thread.
        self._pending: _Batch = []
        self._pending_first_t_s = 0.0
        self._last_seq = -1
        self._batches: collections.deque[_Batch] = collections.deque()
        self._batches_handed = 0  # by the loop thread
        self._batches_sent = 0  # by the link thread
        self._outbox: collections.deque[_Outgoing] = collections.deque()
        # Link thread -> loop thread.
        self._inbox: collections.deque[_Request] = collections.deque()
        self._wake_read, self._wake_write = os.pipe()
        os.set_blocking(self._wake_read, False)
        os.set_blocking(self._wake_write, False)  # a full pipe already means "wake up"
        self._wake_pending = False
        self._estop_event = threading.Event()
        self._estop_lock = threading.Lock()
        self._estop_reason = ""
        self._estop_queue: collections.deque[tuple[str, bool]] = collections.deque(maxlen=64)
        self.dropped_messages = 0
        self._closed = False
        # Every socket is a CURVE server; the ZAP handler admits only Genu's client keys
        # (controller/link/keys.py). Nobody else gets a command, a stop or a sample through.
        self.keys = keys if keys is not None else load_keys()
        self._auth = self.keys.authenticator(self._ctx)

        self._command = self._ctx.socket(zmq.ROUTER)
        self._telemetry = self._ctx.socket(zmq.PUB)
        estop = self._ctx.socket(zmq.ROUTER)
        try:
            for sock in (self._command, self._telemetry, estop):
                self.keys.serve(sock)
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
            self._auth.stop()
            if self._own_context:
                self._ctx.term()
            os.close(self._wake_read)
            os.close(self._wake_write)
            raise
        self._listener = EstopListener(estop, self)
        self._listener.start()
        self._worker = LinkWorker(self)
        self._worker.start()

    @property
    def threads(self) -> tuple[threading.Thread, ...]:
        """The server's own Python threads (estop listener, link thread, ZAP handler), to run at
        real-time priority."""
        zap = self._auth.thread
        return (self._listener, self._worker) if zap is None else (self._listener, self._worker, zap)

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
        handled = self._drain_estops(handler) if self._estop_queue else 0
        inbox = self._inbox
        if not inbox:
            return handled
        outbox = self._outbox
        for _ in range(self.max_commands_per_poll):
            if self._estop_queue:
                handled += self._drain_estops(handler)  # a stop that came in meanwhile goes first
            try:
                request = inbox.popleft()
            except IndexError:
                break
            reply = self._dispatch(handler, request.kind, request.args)
            outbox.append((request.envelope, request.request_id, request.override or reply))
            handled += 1
        self._wake()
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

    def _wake(self) -> None:
        """Wake the link thread (loop thread; one byte, only when it is not already woken)."""
        if not self._wake_pending:
            self._wake_pending = True
            with contextlib.suppress(BlockingIOError, OSError):  # full: it is awake anyway; closed: gone
                os.write(self._wake_write, b"\0")

    # -- commands (link thread) --------------------------------------------------------------------

    def _drain_wake(self) -> None:
        # Drain first, then clear the flag: a wake-up written in between stays in the pipe.
        with contextlib.suppress(BlockingIOError, OSError):
            while os.read(self._wake_read, 4096):
                pass
        self._wake_pending = False

    def _receive_commands(self) -> None:
        command = self._command
        while True:
            try:
                frames = command.recv_multipart(zmq.NOBLOCK)
            except zmq.Again:
                return
            except zmq.ZMQError as exc:
                log.error("command socket receive failed: %s", exc)
                return
            envelope, body = _split_envelope(frames)
            answered = self._parse(envelope, body)
            if answered is not None:
                self._send_reply(envelope, *answered)

    def _parse(self, envelope: list[bytes], body: list[bytes]) -> tuple[int | None, Reply] | None:
        """Queue a well-formed command for the tick (None), or the reply the link thread sends itself."""
        if len(body) != 1:
            return None, Reply.refuse(f"a command is one message frame, got {len(body)}")
        raw = body[0]
        try:
            request_id, kind, args = codec.decode_request(raw)
        except CommandRejected as exc:
            return codec.peek_request_id(raw), Reply.refuse(exc.reason, field=exc.field)
        if kind is CommandKind.REPLAY:
            return request_id, self._replay_reply(args)
        if kind is CommandKind.ESTOP:
            reason = args.get("reason")
            text = reason[:200] if isinstance(reason, str) and reason else "emergency stop"
            stop_reply = self.trigger_estop(text, source="command socket", queue=False)  # queued below
            applied = stop_reply.ok and stop_reply.data.get("stopped") is True
            stop_args: dict[str, Any] = {"reason": text, "source": "command", "applied": applied}
            override = None if stop_reply.ok else stop_reply
            # Ahead of every command waiting, as a stop on the estop socket is.
            self._inbox.appendleft(_Request(envelope, request_id, kind, stop_args, override))
            return None
        if len(self._inbox) >= INBOX_LIMIT:
            return request_id, Reply.refuse(
                f"{kind.value}: the controller has {INBOX_LIMIT} commands waiting; try again", field="kind"
            )
        self._inbox.append(_Request(envelope, request_id, kind, args))
        return None

    def _send_reply(self, envelope: list[bytes], request_id: int | None, reply: Reply) -> None:
        if not envelope:
            return
        try:
            self._command.send_multipart([*envelope, codec.encode_reply(request_id, reply)], zmq.NOBLOCK)
        except zmq.ZMQError:
            self.dropped_messages += 1  # requester gone or too slow; it will time out and retry

    def _send_outgoing(self) -> None:
        """The replies and telemetry batches the loop handed over, in the order it did."""
        outbox, batches = self._outbox, self._batches
        while outbox:
            self._send_reply(*outbox.popleft())
        while batches:
            self._send_batch(batches.popleft())
            self._batches_sent += 1

    # -- telemetry (loop thread) -------------------------------------------------------------------

    def publish(self, sample: TelemetrySample) -> None:
        """Hand the sample to the link thread, batched by age and by count.

        The batch goes out as soon as its oldest sample is `max_batch_age_s` old by the tick clock
        (`t_s`; half a tick early, so float rounding never holds it one tick more) or holds
        `batch_samples`: at 200 Hz with the default 2 ms every sample goes at once, at 1 kHz three
        samples go in one message. A clock that went backwards (a restarted loop) sends at once.
        The link thread packs the rows, keeps them in the ring buffer for replay and sends them.

        Raises ValueError if `sample.seq` does not increase: sequence numbers are the recorder's
        only way to detect loss.
        """
        seq = sample.seq
        if seq <= self._last_seq or seq < 0:
            raise ValueError(f"seq={seq} must be greater than the last one, {self._last_seq}, and >= 0")
        self._last_seq = seq
        pending = self._pending
        if not pending:
            self._pending_first_t_s = sample.t_s
        pending.append(sample)
        age_s = sample.t_s - self._pending_first_t_s + 5e-7 * sample.period_us
        if len(pending) >= self.batch_samples or not 0.0 <= age_s < self.max_batch_age_s:
            self.flush()

    def flush(self) -> None:
        """Hand the samples not yet sent to the link thread now."""
        if not self._pending:
            return
        self._batches.append(self._pending)
        self._batches_handed += 1
        self._pending = []
        self._wake()

    def wait_sent(self, timeout_s: float = 2.0) -> bool:
        """Flush, then wait until the link thread has sent every batch handed over (close() sends
        them too, then ends the thread)."""
        self.flush()
        deadline = time.monotonic() + timeout_s
        while self._batches_sent < self._batches_handed:
            if time.monotonic() > deadline or not self._worker.is_alive():
                return False
            time.sleep(0.0005)
        return True

    # -- telemetry (link thread) -------------------------------------------------------------------

    def _send_batch(self, samples: _Batch) -> None:
        """Pack, keep for replay, send (PUB never blocks: a slow subscriber loses, then replays)."""
        rows = [codec.pack_row(sample) for sample in samples]
        ring = self.ring
        for sample, row in zip(samples, rows, strict=True):
            ring.append(sample.seq, row)
        message = codec.batch_message(self.stream_id, samples[0].seq if samples else 0, rows)
        try:
            self._telemetry.send(message, zmq.NOBLOCK)
        except zmq.ZMQError:
            self.dropped_messages += 1

    def send_empty_batch(self) -> None:
        """An empty batch: the stream id and no sample, which lets a new subscriber see it has joined."""
        self._batches.append([])
        self._batches_handed += 1
        self._wake()

    def replay(self, from_seq: int, to_seq: int) -> list[TelemetrySample]:
        """Samples from_seq..to_seq (inclusive) still in the ring buffer (once the link thread is idle)."""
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
        self._worker.closing.set()
        self._wake_pending = False
        self._wake()
        self._worker.join(timeout=2.0)
        self._listener.close()
        self._listener.join(timeout=2.0)
        self._command.close(linger=0)
        self._telemetry.close(linger=0)
        self._auth.stop()
        if self._own_context:
            self._ctx.term()
        os.close(self._wake_read)
        os.close(self._wake_write)

    def __enter__(self) -> LinkServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
