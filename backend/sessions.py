"""Therapy sessions' routes: create, start, pause, stop, emergency stop, live impedance changes,
events, metrics and chart samples (progress across sessions: backend/progress.py). The work is in
backend/session_service.py, the SQL in backend/session_store.py, the shapes in backend/session_models.py.
"""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Query

from backend import session_store as store
from backend.chart_samples import SamplesOut, chart_samples
from backend.context import CareUser, Role, RowId, SeqNo, Svc, visible_patient
from backend.controller_session import close_on_controller, therapy_session_name
from backend.metrics import SessionMetrics
from backend.session_models import (
    EstopIn,
    EventKind,
    EventOut,
    ImpedanceChange,
    NoteIn,
    SessionCreate,
    SessionOut,
    SessionState,
    event_out,
    session_out,
)
from backend.session_service import (
    check_new_session,
    command,
    emergency_stop,
    finish_recording,
    reload,
    session_metrics,
    start_on_controller,
    visible_session,
)
from controller.contract.enums import DeviceKind
from controller.contract.messages import CommandKind

router = APIRouter(tags=["sessions"])

MAX_CHART_POINTS = 5000


@router.post("/api/sessions", status_code=201)
def create_session(body: SessionCreate, user: CareUser, svc: Svc) -> SessionOut:
    patient = visible_patient(svc, user, body.patient_id)
    check_new_session(svc, user, body, patient)
    with svc.store.write() as db:
        session_id = store.insert_session(db, body, user.id, svc.clock())
        svc.audit(db, user, "session.create", "session", session_id)
    return reload(svc, session_id)


@router.get("/api/sessions/{session_id}")
def get_session(session_id: RowId, user: CareUser, svc: Svc) -> SessionOut:
    row = visible_session(svc, user, session_id)
    svc.audit_now(user, "session.read", "session", session_id)
    return session_out(row)


@router.get("/api/patients/{patient_id}/sessions")
def list_sessions(patient_id: RowId, user: CareUser, svc: Svc) -> list[SessionOut]:
    visible_patient(svc, user, patient_id, include_deleted=True)
    rows = store.patient_sessions(svc, patient_id)
    if user.role is Role.TRAINEE:
        rows = [r for r in rows if r["device_kind"] == DeviceKind.SIMULATED.value]
    svc.audit_now(user, "session.list", "patient", patient_id)
    return [session_out(r) for r in rows]


@router.post("/api/sessions/{session_id}/start")
def start_session(session_id: RowId, user: CareUser, svc: Svc) -> SessionOut:
    row = visible_session(svc, user, session_id)
    state = SessionState(row["state"])
    if state not in (SessionState.CREATED, SessionState.PAUSED):
        raise HTTPException(status_code=409, detail=f"session {session_id} is {state.value}; cannot start")
    busy = store.open_session(svc, other_than=session_id)
    if busy is not None:
        raise HTTPException(status_code=409, detail=f"session {busy['id']} is still open; stop it first")
    first = state is SessionState.CREATED
    start_on_controller(svc, user, row, first=first)
    kind = EventKind.START if first else EventKind.RESUME
    with svc.store.write() as db:
        started = {"started_at_unix_s": svc.clock()} if first else {}
        store.set_state_in(db, session_id, SessionState.RUNNING, **started)
        store.add_event(svc, db, session_id, kind, {}, user)
        svc.audit(db, user, f"session.{kind.value}", "session", session_id)
    return reload(svc, session_id)


@router.post("/api/sessions/{session_id}/pause")
def pause_session(session_id: RowId, user: CareUser, svc: Svc) -> SessionOut:
    row = visible_session(svc, user, session_id)
    if row["state"] != SessionState.RUNNING.value:
        raise HTTPException(status_code=409, detail=f"session {session_id} is {row['state']}; cannot pause")
    command(svc, CommandKind.STOP, user=user, session_id=session_id)
    with svc.store.write() as db:
        store.set_state_in(db, session_id, SessionState.PAUSED)
        store.add_event(svc, db, session_id, EventKind.PAUSE, {}, user)
        svc.audit(db, user, "session.pause", "session", session_id)
    return reload(svc, session_id)


@router.post("/api/sessions/{session_id}/stop")
def stop_session(session_id: RowId, user: CareUser, svc: Svc) -> SessionOut:
    row = visible_session(svc, user, session_id)
    if row["state"] not in (SessionState.RUNNING.value, SessionState.PAUSED.value):
        raise HTTPException(status_code=409, detail=f"session {session_id} is {row['state']}; cannot stop")
    command(svc, CommandKind.STOP, user=user, session_id=session_id)
    command(svc, CommandKind.DISABLE, user=user, session_id=session_id)
    close_on_controller(svc, user, therapy_session_name(session_id), session_id)
    store.set_state(svc, session_id, SessionState.STOPPED, stopped_at_unix_s=svc.clock())
    finish_recording(svc, session_id)
    with svc.store.write() as db:
        store.add_event(svc, db, session_id, EventKind.STOP, {}, user)
        svc.audit(db, user, "session.stop", "session", session_id)
    return reload(svc, session_id)


@router.post("/api/sessions/{session_id}/estop")
def estop_session(session_id: RowId, user: CareUser, svc: Svc, body: EstopIn | None = None) -> SessionOut:
    visible_session(svc, user, session_id)
    reply = emergency_stop(svc, user, body.reason if body else "emergency stop from the console")
    if not reply.ok:
        raise HTTPException(
            status_code=503, detail=f"emergency stop not confirmed by the controller: {reply.reason}"
        )
    return reload(svc, session_id)


@router.post("/api/sessions/{session_id}/impedance")
def change_impedance(session_id: RowId, body: ImpedanceChange, user: CareUser, svc: Svc) -> SessionOut:
    row = visible_session(svc, user, session_id)
    if row["state"] not in (SessionState.RUNNING.value, SessionState.PAUSED.value):
        raise HTTPException(status_code=409, detail=f"session {session_id} is {row['state']}; not live")
    command(svc, CommandKind.SET_IMPEDANCE, body.model_dump(), user=user, session_id=session_id)
    with svc.store.write() as db:
        store.add_event(svc, db, session_id, EventKind.SCHEDULE_CHANGE, body.model_dump(), user)
        svc.audit(db, user, "schedule.live_change", "session", session_id)
    return reload(svc, session_id)


@router.get("/api/sessions/{session_id}/events")
def list_events(session_id: RowId, user: CareUser, svc: Svc) -> list[EventOut]:
    visible_session(svc, user, session_id)
    svc.audit_now(user, "session.events.read", "session", session_id)
    return [event_out(r) for r in store.events(svc, session_id)]


@router.post("/api/sessions/{session_id}/events", status_code=201)
def add_note(session_id: RowId, body: NoteIn, user: CareUser, svc: Svc) -> list[EventOut]:
    visible_session(svc, user, session_id)
    with svc.store.write() as db:
        store.add_event(svc, db, session_id, EventKind.NOTE, {"text": body.text}, user)
        svc.audit(db, user, "session.note", "session", session_id)
    return [event_out(r) for r in store.events(svc, session_id)]


@router.get("/api/sessions/{session_id}/metrics")
def get_metrics(session_id: RowId, user: CareUser, svc: Svc) -> SessionMetrics:
    visible_session(svc, user, session_id)
    svc.audit_now(user, "session.metrics.read", "session", session_id)
    return SessionMetrics.model_validate(session_metrics(svc, session_id))


@router.get("/api/sessions/{session_id}/samples")
def get_samples(
    session_id: RowId,
    user: CareUser,
    svc: Svc,
    from_seq: SeqNo = None,
    to_seq: SeqNo = None,
    max_points: int = Query(default=2000, ge=2, le=MAX_CHART_POINTS),
) -> SamplesOut:
    row = visible_session(svc, user, session_id)
    lo = from_seq if from_seq is not None else (row["first_seq"] or 0)
    hi = to_seq if to_seq is not None else (row["last_seq"] if row["last_seq"] is not None else -1)
    conn = svc.store.reader()
    try:
        out = chart_samples(conn, session_id, lo, hi, max_points)
    finally:
        conn.close()
    svc.audit_now(user, "session.samples.read", "session", session_id)
    return out
