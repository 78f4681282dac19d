"""Reading a recorded session for export: metadata and samples in chunks, never all at once."""

from __future__ import annotations

import datetime as dt
import hashlib
import hmac
import io
import json
import secrets
import sqlite3
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import pyarrow as pa

from backend.db import Store
from backend.sample_store import SAMPLE_FIELDS, SCHEMA, UNITS, iter_batches, rechunk

#: Samples per batch handed to the writers: 64 s at 1 kHz, about 13 MB in Arrow; sizes Parquet row groups.
EXPORT_BATCH_ROWS = 65_536

IDENTITY_FIELDS = ("record_number", "first_name", "last_name", "birth_date", "notes")


@dataclass(frozen=True)
class ExportSource:
    """A session ready to export. `reader()` opens a connection of its own for each stream."""

    store: Store
    session: dict[str, Any]
    patient: dict[str, Any]
    schedule: dict[str, Any] | None
    events: list[dict[str, Any]]
    metrics: dict[str, Any]
    pseudonymised: bool
    pseudonym: str
    #: The report's progress across sessions counts sessions on the simulated orthosis only (a trainee's).
    simulated_only: bool = False

    @property
    def session_id(self) -> int:
        return int(self.session["id"])

    def reader(self) -> sqlite3.Connection:
        return self.store.reader()

    def batches(self) -> Iterator[pa.RecordBatch]:
        """Samples in seq order as Arrow record batches of about `EXPORT_BATCH_ROWS` samples."""
        conn = self.reader()
        try:
            yield from rechunk(iter_batches(conn, self.session_id), EXPORT_BATCH_ROWS)
        finally:
            conn.close()

    def tables(self) -> Iterator[pa.Table]:
        """Samples in seq order as tables of about `EXPORT_BATCH_ROWS` samples, the stored blocks as
        their chunks: no copy, for writers that take chunked columns (Parquet, CSV)."""
        conn = self.reader()
        try:
            pending: list[pa.RecordBatch] = []
            count = 0
            for batch in iter_batches(conn, self.session_id):
                pending.append(batch)
                count += batch.num_rows
                if count >= EXPORT_BATCH_ROWS:
                    yield pa.Table.from_batches(pending, schema=SCHEMA)
                    pending, count = [], 0
            if pending:
                yield pa.Table.from_batches(pending, schema=SCHEMA)
        finally:
            conn.close()

    def loop_rate_hz(self) -> float:
        """Nominal loop rate from the median tick period (the controller runs 200 Hz up to 1 kHz)."""
        conn = self.reader()
        try:
            first = next(iter_batches(conn, self.session_id), None)
        finally:
            conn.close()
        if first is None:
            return 200.0
        periods = sorted(p for p in first.column("period_us").to_pylist()[:2001] if p > 0)
        if not periods:
            return 200.0
        return float(round(1e6 / periods[len(periods) // 2], 3))

    def metadata(self) -> dict[str, Any]:
        patient = {k: v for k, v in self.patient.items() if k not in {"deleted", "created_by"}}
        patient["is_demo"] = bool(patient["is_demo"])
        if self.pseudonymised:
            birth = dt.date.fromisoformat(self.patient["birth_date"])
            started = self.session["started_at_unix_s"] or self.session["created_at_unix_s"]
            on = dt.datetime.fromtimestamp(started, dt.UTC).date()
            age = on.year - birth.year - ((on.month, on.day) < (birth.month, birth.day))
            patient = {k: v for k, v in patient.items() if k not in IDENTITY_FIELDS and k != "id"}
            patient["pseudonym"] = self.pseudonym
            patient["age_years_at_session"] = age
        events = self.events
        if self.pseudonymised:
            # Free-text notes may name the patient: the pseudonymised export keeps their time only.
            events = [e | {"detail": {"text": "[removed]"}} if e["kind"] == "note" else e for e in events]
        session = dict(self.session)
        session["recording_complete"] = (
            None if session["recording_complete"] is None else bool(session["recording_complete"])
        )
        return {
            "format": "genu-session/1",
            "pseudonymised": self.pseudonymised,
            "session": session,
            "patient": patient,
            "schedule_version": self.schedule,
            "events": events,
            "metrics": self.metrics,
            "channels": [{"name": n, "unit": UNITS[n]} for n in SAMPLE_FIELDS],
        }

    def metadata_json(self) -> bytes:
        return json.dumps(self.metadata(), indent=2, sort_keys=True).encode("utf-8")

    def file_stem(self) -> str:
        who = self.pseudonym if self.pseudonymised else str(self.patient["record_number"])
        safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in who)
        return f"genu-session-{self.session_id}-{safe}"


def pseudonym_key(store: Store) -> bytes:
    """The installation's pseudonym key, created on first use (never exported)."""
    with store.write() as db:
        rows = list(db.query("SELECT value FROM install_secrets WHERE name = 'pseudonym_key'"))
        if rows:
            return bytes.fromhex(rows[0]["value"])
        key = secrets.token_bytes(32)
        db.execute("INSERT INTO install_secrets (name, value) VALUES ('pseudonym_key', ?)", [key.hex()])
        return key


def pseudonym(key: bytes, patient_id: int) -> str:
    """Stable per patient within this installation, not reversible without the key."""
    return "P-" + hmac.new(key, str(patient_id).encode(), hashlib.sha256).hexdigest()[:12]


class ChunkSink(io.RawIOBase):
    """A write-only file object that hands its bytes to a generator (streaming writers into HTTP)."""

    def __init__(self) -> None:
        super().__init__()
        self._parts: list[bytes] = []
        self._position = 0

    def writable(self) -> bool:
        return True

    def write(self, data: Any) -> int:
        chunk = bytes(data)
        self._parts.append(chunk)
        self._position += len(chunk)
        return len(chunk)

    def tell(self) -> int:
        return self._position

    def drain(self) -> bytes:
        out = b"".join(self._parts)
        self._parts = []
        return out
