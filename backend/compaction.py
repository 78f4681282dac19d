"""Merging finished recordings' small blocks, in the background.

A 30-minute 1 kHz session is 18 000 blocks of 100 ms; merging them (`sample_store.compact`) takes
tens of seconds on a busy machine. The therapist's "finish" must not wait for it, so the backend
queues the session here and answers at once. Readers are never wrong meanwhile: each merge swaps
blocks in one transaction and each read is one statement over one snapshot, so a chart or an export
sees either the small blocks or the merged one, never both or neither. A restart re-queues every
finished session that still has small blocks (a crash mid-merge loses nothing, it only leaves the
rest to do).
"""

from __future__ import annotations

import logging
import queue
import threading
from typing import Any

from backend.sample_store import COMPACT_BLOCK_SAMPLES, compact

log = logging.getLogger(__name__)

#: A session is worth merging when it has at least this many blocks smaller than a merged one.
_SMALL_BLOCKS_WORTH_MERGING = 2


class Compactor:
    """One worker thread that merges queued sessions, one at a time, and stops between transactions
    when the backend shuts down."""

    def __init__(self, store: Any) -> None:
        self._store = store
        self._queue: queue.Queue[int | None] = queue.Queue()
        self._stop = threading.Event()
        self._pending = 0
        self._pending_changed = threading.Condition()
        self._thread = threading.Thread(target=self._run, name="genu-compaction", daemon=True)
        self._thread.start()

    def submit(self, session_id: int) -> None:
        with self._pending_changed:
            self._pending += 1
        self._queue.put(session_id)

    def requeue_unmerged(self, exclude: int | None = None) -> list[int]:
        """Queue every finished session that still has small blocks; returns their ids."""
        rows = self._store.query_all(
            "SELECT b.session_id AS id FROM sample_blocks b JOIN sessions s ON s.id = b.session_id"
            " WHERE s.state NOT IN ('running', 'paused') AND b.sample_count < ?"
            " GROUP BY b.session_id HAVING COUNT(*) >= ?",
            (COMPACT_BLOCK_SAMPLES, _SMALL_BLOCKS_WORTH_MERGING),
        )
        ids = [int(r["id"]) for r in rows if int(r["id"]) != exclude]
        for session_id in ids:
            self.submit(session_id)
        return ids

    def wait_idle(self, timeout_s: float) -> bool:
        """True once every queued session is merged (tests and benchmarks wait on it)."""
        with self._pending_changed:
            return self._pending_changed.wait_for(lambda: self._pending == 0, timeout_s)

    def close(self, timeout_s: float = 5.0) -> None:
        self._stop.set()
        self._queue.put(None)
        self._thread.join(timeout_s)

    def _run(self) -> None:
        while not self._stop.is_set():
            session_id = self._queue.get()
            if session_id is None:
                break
            try:
                merged = compact(self._store, session_id, should_stop=self._stop.is_set)
                log.info("session %d: %d small blocks merged", session_id, merged)
            except Exception:  # a failed merge leaves the small blocks, which read just as well
                log.exception("session %d: merging its blocks failed", session_id)
            with self._pending_changed:
                self._pending -= 1
                self._pending_changed.notify_all()
