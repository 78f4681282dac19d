"""Backend side of the telemetry stream: receive, detect sequence gaps, fill them by REPLAY.

Every sample carries a sequence number that grows by one per tick. The subscriber remembers the
next number it expects; a jump forward is a gap, recorded in `missing_ranges()` and filled from the
controller's ring buffer with `fill_gaps(client)`. A subscriber restarted after a pause is given
`expect_seq` (the number after the last one it stored) and `expect_stream` (the stream id it saw)
so the samples sent while it was away count as a gap too. Every controller run publishes under a
fresh stream id: a new id means the controller restarted, and earlier gaps, which no ring buffer
holds any more, move to `lost_ranges()`; a replay from another stream is never mixed in. Within one
stream, numbers going backwards (which one TCP stream cannot do) are dropped and counted.

Thread-safety: a subscriber belongs to one thread (ZeroMQ sockets are not thread-safe).
"""

from __future__ import annotations

import logging
import math

import zmq

from controller.contract.messages import CommandKind, TelemetrySample
from controller.link import codec
from controller.link.client import LinkClient
from controller.link.keys import LinkKeys, load_keys

log = logging.getLogger(__name__)

#: Range of sequence numbers, both ends included.
SeqRange = tuple[int, int]


class TelemetrySubscriber:
    """SUB socket on the controller's telemetry endpoint, with gap bookkeeping."""

    def __init__(
        self,
        endpoint: str,
        *,
        expect_seq: int | None = None,
        expect_stream: int | None = None,
        receive_hwm_messages: int = 20_000,
        max_messages_per_receive: int = 2000,
        context: zmq.Context[zmq.Socket[bytes]] | None = None,
        keys: LinkKeys | None = None,
    ) -> None:
        if expect_seq is not None and expect_seq < 0:
            raise ValueError(f"expect_seq={expect_seq} must not be negative")
        # The process-wide context by default, never terminated here: a private context that became
        # garbage with a socket still open would block the collector (and so a tick) in term().
        self._own_context = False
        self._ctx: zmq.Context[zmq.Socket[bytes]] = context if context is not None else zmq.Context.instance()
        self._socket = self._ctx.socket(zmq.SUB)
        self._socket.setsockopt(zmq.LINGER, 0)
        self._socket.setsockopt(zmq.RCVHWM, receive_hwm_messages)
        self._socket.setsockopt(zmq.SUBSCRIBE, b"")
        (keys if keys is not None else load_keys()).connect(self._socket)
        self._socket.connect(endpoint)
        self.max_messages_per_receive = max_messages_per_receive
        self._expected: int | None = expect_seq
        self._stream: int | None = expect_stream
        self._missing: list[SeqRange] = []
        self._lost: list[SeqRange] = []
        self.malformed_messages = 0
        self.received_messages = 0
        self.duplicates = 0
        self.restarts = 0

    @property
    def stream_id(self) -> int | None:
        """Stream id of the controller run being received (None before the first message)."""
        return self._stream

    @property
    def next_seq(self) -> int | None:
        """The sequence number expected next (None before the first sample without `expect_seq`)."""
        return self._expected

    def missing_ranges(self) -> list[SeqRange]:
        """Gaps seen on the stream and not yet filled, oldest first."""
        return list(self._missing)

    def lost_ranges(self) -> list[SeqRange]:
        """Gaps that can no longer be filled (overwritten in the ring, or a controller restart)."""
        return list(self._lost)

    def receive(self, timeout_s: float) -> list[TelemetrySample]:
        """Wait up to timeout_s for telemetry, then take everything already queued (bounded)."""
        if not (math.isfinite(timeout_s) and timeout_s >= 0.0):
            raise ValueError(f"timeout_s={timeout_s!r} must be a finite, non-negative time")
        samples: list[TelemetrySample] = []
        if not self._socket.poll(round(timeout_s * 1000.0), zmq.POLLIN):
            return samples
        for _ in range(self.max_messages_per_receive):
            try:
                raw = self._socket.recv(zmq.NOBLOCK)
            except zmq.Again:
                break
            try:
                stream, batch = codec.decode_batch(raw)
            except ValueError as exc:
                self.malformed_messages += 1
                log.warning("telemetry message dropped: %s", exc)
                continue
            self.received_messages += 1
            if stream != self._stream:
                self._new_stream(stream)
            for sample in batch:
                if self._accept(sample.seq):
                    samples.append(sample)
        return samples

    def _new_stream(self, stream: int) -> None:
        if self._stream is not None:
            self.restarts += 1
            log.warning("telemetry stream changed: the controller restarted; %d gap(s) lost",
                        len(self._missing))
            self._lost.extend(self._missing)
            self._missing = []
            self._expected = None
        self._stream = stream

    def _accept(self, seq: int) -> bool:
        expected = self._expected
        if expected is None or seq == expected:
            self._expected = seq + 1
            return True
        if seq > expected:
            self._missing.append((expected, seq - 1))
            self._expected = seq + 1
            return True
        self.duplicates += 1
        return False

    def fill_gaps(self, client: LinkClient, timeout_s: float = 1.0) -> list[TelemetrySample]:
        """Ask the controller to REPLAY every missing range; the recovered samples, in order.

        Ranges the controller no longer holds move to `lost_ranges()`; ranges it could not serve
        now (no reply) stay missing for the next call.
        """
        recovered: list[TelemetrySample] = []
        still_missing: list[SeqRange] = []
        for first, last in self._missing:
            seq = first
            while seq <= last:
                reply = client.request(CommandKind.REPLAY, {"from_seq": seq, "to_seq": last}, timeout_s)
                if not reply.ok:
                    log.warning("replay of %d..%d failed: %s", seq, last, reply.reason)
                    still_missing.append((seq, last))
                    break
                data = reply.data
                if data.get("stream_id") != self._stream:
                    log.warning("replay of %d..%d from another controller run: lost", seq, last)
                    self._lost.append((seq, last))
                    break
                oldest = data.get("oldest_seq")
                next_seq = data.get("next_seq")
                packed = data.get("packed_rows")
                if not (isinstance(next_seq, int) and isinstance(packed, bytes) and isinstance(oldest, int)):
                    log.warning("malformed replay reply for %d..%d", seq, last)
                    still_missing.append((seq, last))
                    break
                try:
                    rows = [s for s in codec.decode_rows(packed) if seq <= s.seq <= last]
                except ValueError as exc:
                    log.warning("replay of %d..%d unreadable: %s", seq, last, exc)
                    still_missing.append((seq, last))
                    break
                self._note_lost(seq, min(next_seq, last + 1), rows, oldest)
                recovered.extend(rows)
                if next_seq <= seq:  # a controller that does not advance would loop for ever
                    still_missing.append((seq, last))
                    break
                seq = next_seq
        self._missing = still_missing
        recovered.sort(key=lambda s: s.seq)
        return recovered

    def _note_lost(self, first: int, end: int, rows: list[TelemetrySample], oldest: int) -> None:
        """Record the numbers in first..end-1 that the replay did not return as lost."""
        have = {s.seq for s in rows}
        run_start: int | None = None
        for seq in range(first, end):
            if seq in have:
                if run_start is not None:
                    self._lost.append((run_start, seq - 1))
                    run_start = None
            elif run_start is None:
                run_start = seq
        if run_start is not None:
            self._lost.append((run_start, end - 1))
        if oldest > first:
            log.info("replay: samples before %d are no longer in the controller's ring buffer", oldest)

    def close(self) -> None:
        self._socket.close(linger=0)
        if self._own_context:
            self._ctx.term()

    def __enter__(self) -> TelemetrySubscriber:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
