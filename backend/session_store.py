"""The therapy sessions' SQL: the sessions, their events and their stored metrics. Functions that
take `db` run inside the caller's write transaction; the others open their own."""

from __future__ import annotations

import json
from typing import Any

import sqlite_utils

from backend.context import Services, User
from backend.session_models import EventKind, SessionCreate, SessionState


def session_row(svc: Services, session_id: int) -> dict[str, Any] | None:
    return svc.store.query_one("SELECT * FROM sessions WHERE id = ?", (session_id,))


def patient_sessions(svc: Services, patient_id: int) -> list[dict[str, Any]]:
    return svc.store.query_all("SELECT * FROM sessions WHERE patient_id = ? ORDER BY id", (patient_id,))


def open_session(svc: Services, other_than: int | None = None) -> dict[str, Any] | None:
    """The running or paused session (other than `other_than`), if any."""
    if other_than is None:
        return svc.store.query_one("SELECT id FROM sessions WHERE state IN ('running', 'paused')")
    return svc.store.query_one(
        "SELECT id FROM sessions WHERE state IN ('running', 'paused') AND id != ?", (other_than,)
    )


def insert_session(db: sqlite_utils.Database, body: SessionCreate, created_by: int, now_s: float) -> int:
    cursor = db.execute(
        "INSERT INTO sessions (patient_id, schedule_version_id, mode, torque_controller, device_kind,"
        " device_serial, state, created_by, created_at_unix_s, torque_signal_json, gait_timing)"
        " VALUES (?, ?, ?, ?, ?, ?, 'created', ?, ?, ?, ?)",
        [
            body.patient_id,
            body.schedule_version_id,
            body.mode.value,
            body.torque_controller.value,
            body.device.value,
            body.device_serial.strip(),
            created_by,
            now_s,
            None if body.signal is None else body.signal.model_dump_json(),
            body.gait_timing.value,
        ],
    )
    return int(cursor.lastrowid or 0)


def set_state_in(db: sqlite_utils.Database, session_id: int, state: SessionState, **columns: Any) -> None:
    sets = ", ".join(["state = ?", *(f"{k} = ?" for k in columns)])
    db.execute(f"UPDATE sessions SET {sets} WHERE id = ?", [state.value, *columns.values(), session_id])


def set_state(svc: Services, session_id: int, state: SessionState, **columns: Any) -> None:
    with svc.store.write() as db:
        set_state_in(db, session_id, state, **columns)


def add_event(
    svc: Services, db: Any, session_id: int, kind: EventKind, detail: dict[str, Any], user: User | None
) -> None:
    db.execute(
        "INSERT INTO session_events (session_id, at_unix_s, kind, detail_json, account_id)"
        " VALUES (?, ?, ?, ?, ?)",
        [session_id, svc.clock(), kind.value, json.dumps(detail), user.id if user else None],
    )


def events(svc: Services, session_id: int) -> list[dict[str, Any]]:
    return svc.store.query_all("SELECT * FROM session_events WHERE session_id = ? ORDER BY id", (session_id,))


def close_recording(db: sqlite_utils.Database, session_id: int, reason: str) -> None:
    """Mark a record complete (or incomplete, with the reason) unless the recorder already did."""
    db.execute(
        "UPDATE sessions SET recording_complete = ?, incomplete_reason = ? WHERE id = ?"
        " AND recording_complete IS NULL",
        [0 if reason else 1, reason, session_id],
    )


def store_metrics(db: sqlite_utils.Database, session_id: int, metrics: dict[str, Any], now_s: float) -> None:
    db.execute(
        "INSERT OR REPLACE INTO session_metrics (session_id, metrics_json, computed_at_unix_s)"
        " VALUES (?, ?, ?)",
        [session_id, json.dumps(metrics), now_s],
    )


def stored_metrics(svc: Services, session_id: int) -> dict[str, Any] | None:
    stored = svc.store.query_one(
        "SELECT metrics_json FROM session_metrics WHERE session_id = ?", (session_id,)
    )
    if stored is None:
        return None
    metrics: dict[str, Any] = json.loads(stored["metrics_json"])
    return metrics
