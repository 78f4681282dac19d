"""The recorder: stores every telemetry sample of a running session, fills gaps, closes the record.

Hot path: samples are buffered and written once per transaction (every 100 ms or `batch_size`
samples) as columnar blocks of consecutive samples (backend/sample_store.py); a sample counts as
acknowledged only once its transaction committed (`acknowledged_seq`). Each sequence number is
stored once: duplicates (a replayed sample that also arrived on the stream) are dropped here.
Sequence numbers reveal lost samples; the recorder asks the controller to replay them from its ring
buffer (CommandKind.REPLAY) and inserts them whether they come back in the reply or on the stream.
A record that cannot be completed is marked incomplete with its last sample and the missing ranges.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from backend.db import Store
from backend.device_link import DeviceLink, samples_from_reply
from backend.sample_store import backfill_overview, insert_blocks, stats
from controller.contract.messages import CommandKind, TelemetrySample


@dataclass(frozen=True)
class RecordingResult:
    session_id: int
    sample_count: int
    first_seq: int | None
    last_seq: int | None
    complete: bool
    missing: tuple[tuple[int, int], ...]
    reason: str


class SeqGaps:
    """Missing sequence numbers as closed, sorted, disjoint ranges."""

    def __init__(self) -> None:
        self._ranges: list[tuple[int, int]] = []

    def add(self, lo: int, hi: int) -> None:
        if lo <= hi:
            self._ranges.append((lo, hi))
            self._ranges.sort()

    def remove(self, seq: int) -> bool:
        """Take `seq` out of the gaps; False when it was not missing (a duplicate)."""
        for i, (lo, hi) in enumerate(self._ranges):
            if lo <= seq <= hi:
                pieces = [(a, b) for a, b in ((lo, seq - 1), (seq + 1, hi)) if a <= b]
                self._ranges[i : i + 1] = pieces
                return True
        return False

    def ranges(self) -> tuple[tuple[int, int], ...]:
        return tuple(self._ranges)

    def count(self) -> int:
        return sum(hi - lo + 1 for lo, hi in self._ranges)

    def __bool__(self) -> bool:
        return bool(self._ranges)


class Recorder:
    def __init__(
        self,
        store: Store,
        link: DeviceLink | None,
        clock: Callable[[], float],
        *,
        batch_size: int = 1000,
        flush_interval_s: float = 0.1,
        replay_interval_s: float = 0.25,
        replay_timeout_s: float = 1.0,
    ) -> None:
        self._store = store
        self._link = link
        self._clock = clock
        self._batch_size = batch_size
        self._flush_interval_s = flush_interval_s
        self._replay_interval_s = replay_interval_s
        self._replay_timeout_s = replay_timeout_s
        self._lock = threading.RLock()
        self._session_id: int | None = None
        self._pending: list[TelemetrySample] = []
        self._gaps = SeqGaps()
        self._first_seq: int | None = None
        self._next_seq: int | None = None
        self._last_flush_s = clock()
        self._last_replay_s = float("-inf")
        self._acknowledged_seq: int | None = None
        self._count = 0

    @property
    def session_id(self) -> int | None:
        return self._session_id

    @property
    def acknowledged_seq(self) -> int | None:
        """Highest sequence number stored and committed with no gap before it."""
        return self._acknowledged_seq

    def missing_ranges(self) -> tuple[tuple[int, int], ...]:
        with self._lock:
            return self._gaps.ranges()

    def begin(self, session_id: int) -> None:
        """Attach the stream to a session; its first sample sets where the record starts."""
        with self._lock:
            if self._session_id is not None and self._session_id != session_id:
                raise RuntimeError(f"recorder is busy with session {self._session_id}")
            if self._session_id == session_id:
                return
            self._session_id = session_id
            self._pending = []
            self._gaps = SeqGaps()
            with self._store.read() as db:
                row = next(
                    iter(
                        db.query(
                            "SELECT first_seq, last_seq, sample_count FROM sessions WHERE id = ?",
                            [session_id],
                        )
                    )
                )
            self._first_seq = row["first_seq"]
            self._next_seq = None if row["last_seq"] is None else row["last_seq"] + 1
            self._count = int(row["sample_count"])
            self._acknowledged_seq = row["last_seq"]
            self._last_flush_s = self._clock()

    def abandon(self) -> None:
        """Detach from a session that never started: keep what was committed, drop the buffer."""
        with self._lock:
            self.flush()
            self._session_id = None
            self._pending = []
            self._gaps = SeqGaps()
            self._first_seq = self._next_seq = None

    def ingest(self, samples: Iterable[TelemetrySample]) -> None:
        """Take samples from the stream or a replay (any order, duplicates allowed)."""
        with self._lock:
            if self._session_id is None:
                return
            for sample in samples:
                seq = sample.seq
                if self._next_seq is None:
                    if self._first_seq is None:
                        self._first_seq = seq
                    self._next_seq = seq
                if seq < self._first_seq:  # type: ignore[operator]
                    continue
                if seq >= self._next_seq:
                    self._gaps.add(self._next_seq, seq - 1)
                    self._next_seq = seq + 1
                elif not self._gaps.remove(seq):
                    continue  # already stored or buffered
                self._pending.append(sample)
            if len(self._pending) >= self._batch_size:
                self.flush()

    def poll(self) -> None:
        """Called by the telemetry pump after each receive: timed flush and replay of gaps."""
        with self._lock:
            if self._session_id is None:
                return
            now = self._clock()
            if self._pending and now - self._last_flush_s >= self._flush_interval_s:
                self.flush()
            if self._gaps and now - self._last_replay_s >= self._replay_interval_s:
                self._last_replay_s = now
                self.request_replay()

    def flush(self) -> int:
        """Write the buffered samples in one transaction; returns how many rows were new."""
        with self._lock:
            self._last_flush_s = self._clock()
            if self._session_id is None or not self._pending:
                return 0
            batch, self._pending = self._pending, []
            session_id = self._session_id
            with self._store.write() as db:
                inserted = insert_blocks(db.conn, session_id, batch)
                self._count += inserted
                last_seq = (self._next_seq - 1) if self._next_seq is not None else None
                db.execute(
                    "UPDATE sessions SET first_seq = ?, last_seq = ?, sample_count = ? WHERE id = ?",
                    [self._first_seq, last_seq, self._count, session_id],
                )
            # Committed: only now do these samples count as acknowledged.
            ranges = self._gaps.ranges()
            if self._next_seq is not None:
                self._acknowledged_seq = (ranges[0][0] - 1) if ranges else self._next_seq - 1
            return inserted

    def request_replay(self) -> None:
        """Ask the controller to resend every missing range; ingest what the reply carries."""
        link = self._link
        if link is None:
            return
        for lo, hi in self.missing_ranges():
            reply = link.request(
                CommandKind.REPLAY, {"from_seq": lo, "to_seq": hi}, timeout_s=self._replay_timeout_s
            )
            self.ingest(samples_from_reply(reply))

    def finish(self, *, reason: str = "") -> RecordingResult:
        """Flush, try once more to fill gaps, and close the record (complete or incomplete)."""
        with self._lock:
            session_id = self._session_id
            if session_id is None:
                raise RuntimeError("recorder is not recording")
            self.flush()
            if self._gaps:
                self.request_replay()
                self.flush()
            missing = self._gaps.ranges()
            problems = []
            if missing:
                shown = ", ".join(f"{lo}-{hi}" for lo, hi in missing[:10])
                problems.append(f"{self._gaps.count()} samples missing (seq {shown})")
            if reason:
                problems.append(reason)
            complete = not problems
            text = "; ".join(problems)
            with self._store.write() as db:
                db.execute(
                    "UPDATE sessions SET recording_complete = ?, incomplete_reason = ? WHERE id = ?",
                    [int(complete), text, session_id],
                )
            result = RecordingResult(
                session_id,
                self._count,
                self._first_seq,
                (self._next_seq - 1) if self._next_seq is not None else None,
                complete,
                missing,
                text,
            )
            self._session_id = None
            self._pending = []
            self._gaps = SeqGaps()
            self._first_seq = self._next_seq = None
            return result


def recover_interrupted(store: Store, now_unix_s: float, resume: int | None = None) -> list[int]:
    """At start: sessions left running by a crash are closed as incomplete at their last stored sample,
    and sessions recorded before schema version 5 get their chart overview (`backfill_overview`).

    `resume` is the session the controller still has open (its ring buffer holds what this backend
    missed): it stays open, with an event saying from where it resumes, and the recorder takes it up
    again (`Recorder.begin`), replaying the gap from the last committed sample."""
    backfill_overview(store)
    with store.write() as db:
        rows = list(db.query("SELECT id, last_seq FROM sessions WHERE state IN ('running', 'paused')"))
        for row in rows:
            if row["id"] == resume:
                db.execute(
                    "INSERT INTO session_events (session_id, at_unix_s, kind, detail_json, account_id)"
                    " VALUES (?, ?, 'fault', ?, NULL)",
                    [
                        row["id"],
                        now_unix_s,
                        json.dumps({"code": "backend_restarted", "resumed_after_seq": row["last_seq"]}),
                    ],
                )
                continue
            lo, hi, n = stats(db.conn, row["id"])
            db.execute(
                "UPDATE sessions SET state = 'aborted', stopped_at_unix_s = ?, recording_complete = 0,"
                " incomplete_reason = ?, first_seq = ?, last_seq = ?, sample_count = ? WHERE id = ?",
                [
                    now_unix_s,
                    f"recording interrupted (backend stopped); last sample seq {hi}",
                    lo,
                    hi,
                    n,
                    row["id"],
                ],
            )
            db.execute(
                "INSERT INTO session_events (session_id, at_unix_s, kind, detail_json, account_id)"
                " VALUES (?, ?, 'fault', ?, NULL)",
                [row["id"], now_unix_s, '{"code": "recording_interrupted"}'],
            )
    return [int(r["id"]) for r in rows if r["id"] != resume]
