"""Therapy sessions: create, start, pause, stop, emergency stop, live impedance changes, events,
metrics, chart samples and progress across sessions.
"""

from __future__ import annotations

import json
import math
import threading
from enum import StrEnum
from typing import Any

from fastapi import APIRouter, HTTPException, Query
from pydantic import BaseModel, ConfigDict, Field, StrictFloat, TypeAdapter

from backend.chart_samples import SamplesOut, chart_samples
from backend.context import (
    INT64_MAX,
    CareUser,
    Role,
    RowId,
    SeqNo,
    Services,
    Svc,
    User,
    visible_patient,
)
from backend.controller_session import (
    close_on_controller,
    open_on_controller,
    record_command,
    reported_device,
    therapy_session_name,
)
from backend.device_link import LinkReply
from backend.metrics import SessionMetrics, compute_metrics
from backend.sample_store import compact, summarise_overview
from backend.schedules import (
    DAMPING_MAX_NM_S_PER_RAD,
    STIFFNESS_MAX_NM_PER_RAD,
    controller_schedule,
    load_version,
)
from backend.text_fields import FreeText, JsonInt, OneLine
from backend.torque_signal import TorqueSignalIn, controller_args
from controller.contract.enums import ControlMode, DeviceKind, GaitTiming, TorqueControllerKind
from controller.contract.messages import CommandKind

router = APIRouter(tags=["sessions"])

MAX_CHART_POINTS = 5000


class SessionState(StrEnum):
    CREATED = "created"
    RUNNING = "running"
    PAUSED = "paused"
    STOPPED = "stopped"
    ABORTED = "aborted"  # ended by an emergency stop or a crash


class EventKind(StrEnum):
    START = "start"
    PAUSE = "pause"
    RESUME = "resume"
    STOP = "stop"
    ESTOP = "estop"
    FAULT = "fault"
    SCHEDULE_CHANGE = "schedule_change"
    MODE_CHANGE = "mode_change"
    NOTE = "note"
    COMMAND = "command"  # a command sent to the controller: arguments and answer


class SessionCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    patient_id: JsonInt = Field(ge=1, le=INT64_MAX)
    schedule_version_id: JsonInt | None = Field(default=None, ge=1, le=INT64_MAX)
    mode: ControlMode
    torque_controller: TorqueControllerKind = TorqueControllerKind.HINF
    device: DeviceKind
    device_serial: OneLine = Field(default="", max_length=64)
    #: Required for mode torque_tracking, refused for every other mode.
    signal: TorqueSignalIn | None = None
    #: Variable impedance: the gait progress from the reference's clock (the orthosis leads, CEP 2015
    #: sec. 5.2) or estimated from the knee (the patient leads). Other modes take the default only.
    gait_timing: GaitTiming = GaitTiming.TRAJECTORY


class SessionOut(BaseModel):
    id: int
    patient_id: int
    schedule_version_id: int | None
    mode: ControlMode
    torque_controller: TorqueControllerKind
    device: DeviceKind
    device_serial: str
    state: SessionState
    created_by: int
    created_at_unix_s: float
    started_at_unix_s: float | None
    stopped_at_unix_s: float | None
    first_seq: int | None
    last_seq: int | None
    sample_count: int
    recording_complete: bool | None
    incomplete_reason: str
    signal: TorqueSignalIn | None = None
    gait_timing: GaitTiming = GaitTiming.TRAJECTORY


_SIGNAL = TypeAdapter(TorqueSignalIn)


def _unprocessable(field: str, kind: str, msg: str) -> HTTPException:
    return HTTPException(
        status_code=422, detail=[{"loc": ["body", *field.split(".")], "type": kind, "msg": msg}]
    )


class ImpedanceChange(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    stiffness_nm_per_rad: StrictFloat = Field(ge=0.0, le=STIFFNESS_MAX_NM_PER_RAD)
    damping_nm_s_per_rad: StrictFloat = Field(ge=0.0, le=DAMPING_MAX_NM_S_PER_RAD)


class NoteIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    text: FreeText = Field(min_length=1, max_length=4000)


class EstopIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    reason: OneLine = Field(default="emergency stop from the console", max_length=200)


class EventOut(BaseModel):
    id: int
    session_id: int
    at_unix_s: float
    kind: EventKind
    detail: dict[str, Any]
    account_id: int | None


def session_out(row: dict[str, Any]) -> SessionOut:
    complete = row["recording_complete"]
    return SessionOut(
        id=row["id"],
        patient_id=row["patient_id"],
        schedule_version_id=row["schedule_version_id"],
        mode=ControlMode(row["mode"]),
        torque_controller=TorqueControllerKind(row["torque_controller"]),
        device=DeviceKind(row["device_kind"]),
        device_serial=row["device_serial"],
        state=SessionState(row["state"]),
        created_by=row["created_by"],
        created_at_unix_s=row["created_at_unix_s"],
        started_at_unix_s=row["started_at_unix_s"],
        stopped_at_unix_s=row["stopped_at_unix_s"],
        first_seq=row["first_seq"],
        last_seq=row["last_seq"],
        sample_count=row["sample_count"],
        recording_complete=None if complete is None else bool(complete),
        incomplete_reason=row["incomplete_reason"],
        signal=_SIGNAL.validate_json(row["torque_signal_json"]) if row["torque_signal_json"] else None,
        gait_timing=GaitTiming(row["gait_timing"]),
    )


def visible_session(svc: Services, user: User, session_id: int) -> dict[str, Any]:
    """The session row if its patient is visible to this user (trainees: demo, simulated); else 404."""
    row = svc.store.query_one("SELECT * FROM sessions WHERE id = ?", (session_id,))
    if row is None:
        raise HTTPException(status_code=404, detail=f"session {session_id} not found")
    try:
        visible_patient(svc, user, row["patient_id"], include_deleted=True)
    except HTTPException as exc:
        raise HTTPException(status_code=404, detail=f"session {session_id} not found") from exc
    if user.role is Role.TRAINEE and row["device_kind"] != DeviceKind.SIMULATED.value:
        raise HTTPException(status_code=404, detail=f"session {session_id} not found")
    return row


def add_event(
    svc: Services, db: Any, session_id: int, kind: EventKind, detail: dict[str, Any], user: User | None
) -> None:
    db.execute(
        "INSERT INTO session_events (session_id, at_unix_s, kind, detail_json, account_id)"
        " VALUES (?, ?, ?, ?, ?)",
        [session_id, svc.clock(), kind.value, json.dumps(detail), user.id if user else None],
    )


def command(
    svc: Services,
    kind: CommandKind,
    args: dict[str, Any] | None = None,
    *,
    user: User | None = None,
    session_id: int | None = None,
) -> LinkReply:
    """Send a command to the controller; 503 without a controller, 409 with its reason when refused.
    Accepted or refused, it is recorded (backend/controller_session.py)."""
    if svc.link is None:
        raise HTTPException(status_code=503, detail="controller not connected")
    reply = svc.link.request(kind, args, timeout_s=svc.settings.controller_timeout_s)
    record_command(svc, user, kind, args, reply, session_id)
    if not reply.ok:
        raise HTTPException(status_code=409, detail=f"controller refused {kind.value}: {reply.reason}")
    return reply


def _set_state(svc: Services, session_id: int, state: SessionState, **columns: Any) -> None:
    with svc.store.write() as db:
        sets = ", ".join(["state = ?", *(f"{k} = ?" for k in columns)])
        db.execute(f"UPDATE sessions SET {sets} WHERE id = ?", [state.value, *columns.values(), session_id])


def _reload(svc: Services, session_id: int) -> SessionOut:
    row = svc.store.query_one("SELECT * FROM sessions WHERE id = ?", (session_id,))
    assert row is not None
    return session_out(row)


def _finish_recording(svc: Services, session_id: int, reason: str = "") -> None:
    recorder = svc.recorder
    if recorder is not None and recorder.session_id == session_id:
        recorder.finish(reason=reason)
    else:
        with svc.store.write() as db:
            db.execute(
                "UPDATE sessions SET recording_complete = ?, incomplete_reason = ? WHERE id = ?"
                " AND recording_complete IS NULL",
                [0 if reason else 1, reason, session_id],
            )
    with svc.store.write() as db:
        summarise_overview(db, session_id)
    conn = svc.store.reader()
    try:
        metrics = compute_metrics(conn, session_id)
    finally:
        conn.close()
    with svc.store.write() as db:
        db.execute(
            "INSERT OR REPLACE INTO session_metrics (session_id, metrics_json, computed_at_unix_s)"
            " VALUES (?, ?, ?)",
            [session_id, json.dumps(metrics), svc.clock()],
        )
    # The record is closed: its 100 ms blocks are merged in the background (exports then decode a
    # few large ones); the therapist's "finish" does not wait for it (backend/compaction.py).
    if svc.compactor is not None:
        svc.compactor.submit(session_id)
    else:
        compact(svc.store, session_id)


@router.post("/api/sessions", status_code=201)
def create_session(body: SessionCreate, user: CareUser, svc: Svc) -> SessionOut:
    patient = visible_patient(svc, user, body.patient_id)
    if body.mode is ControlMode.TORQUE_TRACKING:
        if body.signal is None:
            raise _unprocessable(
                "signal", "missing", "signal (sine, chirp or step) is required for mode torque_tracking"
            )
        if body.signal.peak_nm() > patient["torque_limit_nm"]:
            raise _unprocessable(
                "signal.amplitude_nm",
                "less_than_equal",
                f"signal peak {body.signal.peak_nm():g} N m exceeds the patient's torque limit"
                f" {patient['torque_limit_nm']:g} N m",
            )
    elif body.signal is not None:
        raise _unprocessable(
            "signal", "extra_forbidden", f"signal is only for mode torque_tracking, not {body.mode.value}"
        )
    if body.gait_timing is not GaitTiming.TRAJECTORY and body.mode is not ControlMode.VARIABLE_IMPEDANCE:
        raise _unprocessable(
            "gait_timing",
            "extra_forbidden",
            f"gait_timing {body.gait_timing.value} is only for mode variable_impedance,"
            f" not {body.mode.value}",
        )
    if user.role is Role.TRAINEE and body.device is not DeviceKind.SIMULATED:
        raise HTTPException(status_code=403, detail="trainees may only use the simulated device")
    if body.device is DeviceKind.REAL and not body.device_serial.strip():
        raise HTTPException(
            status_code=422,
            detail=[
                {
                    "loc": ["body", "device_serial"],
                    "type": "missing",
                    "msg": "device_serial is required for a real device",
                }
            ],
        )
    if body.schedule_version_id is not None:
        try:
            version = load_version(svc, user, body.schedule_version_id)
        except HTTPException as exc:
            raise HTTPException(
                status_code=422,
                detail=[
                    {
                        "loc": ["body", "schedule_version_id"],
                        "type": "not_found",
                        "msg": f"schedule version {body.schedule_version_id} does not exist",
                    }
                ],
            ) from exc
        if version.patient_id != body.patient_id:
            raise HTTPException(
                status_code=422,
                detail=[
                    {
                        "loc": ["body", "schedule_version_id"],
                        "type": "wrong_patient",
                        "msg": f"schedule version {body.schedule_version_id} belongs to another patient",
                    }
                ],
            )
    elif body.mode in (ControlMode.VARIABLE_IMPEDANCE, ControlMode.FIXED_IMPEDANCE):
        raise HTTPException(
            status_code=422,
            detail=[
                {
                    "loc": ["body", "schedule_version_id"],
                    "type": "missing",
                    "msg": f"schedule_version_id is required for mode {body.mode.value}",
                }
            ],
        )
    with svc.store.write() as db:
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
                user.id,
                svc.clock(),
                None if body.signal is None else body.signal.model_dump_json(),
                body.gait_timing.value,
            ],
        )
        session_id = int(cursor.lastrowid or 0)
        svc.audit(db, user, "session.create", "session", session_id)
    return _reload(svc, session_id)


@router.get("/api/sessions/{session_id}")
def get_session(session_id: RowId, user: CareUser, svc: Svc) -> SessionOut:
    row = visible_session(svc, user, session_id)
    svc.audit_now(user, "session.read", "session", session_id)
    return session_out(row)


@router.get("/api/patients/{patient_id}/sessions")
def list_sessions(patient_id: RowId, user: CareUser, svc: Svc) -> list[SessionOut]:
    visible_patient(svc, user, patient_id, include_deleted=True)
    rows = svc.store.query_all("SELECT * FROM sessions WHERE patient_id = ? ORDER BY id", (patient_id,))
    if user.role is Role.TRAINEE:
        rows = [r for r in rows if r["device_kind"] == DeviceKind.SIMULATED.value]
    svc.audit_now(user, "session.list", "patient", patient_id)
    return [session_out(r) for r in rows]


def _require_device(svc: Services, user: User, row: dict[str, Any]) -> None:
    """The controller says which device it drives; the session's label and the role must fit it."""
    lost = svc.extras.get("controller_lost")
    if lost:
        raise HTTPException(
            status_code=409, detail=f"{lost}; reset the fault on the device screen before a new start"
        )
    reported = reported_device(svc)
    if reported is None:
        raise HTTPException(
            status_code=503, detail="the controller is not connected or does not say what it drives"
        )
    if user.role is Role.TRAINEE and reported is not DeviceKind.SIMULATED:
        raise HTTPException(
            status_code=403,
            detail="trainees may only drive the simulated device; the controller drives the"
            f" {reported.value} one",
        )
    if reported.value != row["device_kind"]:
        raise HTTPException(
            status_code=409,
            detail=f"session {row['id']} is for the {row['device_kind']} device; the controller drives the"
            f" {reported.value} one",
        )


def session_mode_args(svc: Services, user: User, row: dict[str, Any]) -> dict[str, Any]:
    """SET_MODE's arguments for the session's own mode (at its start, and back from a live switch)."""
    mode_args: dict[str, Any] = {"mode": row["mode"]}
    if row["schedule_version_id"] is not None and row["mode"] == ControlMode.FIXED_IMPEDANCE.value:
        # Fixed impedance runs the schedule's first phase for the whole session.
        first = load_version(svc, user, row["schedule_version_id"]).phases[0]
        mode_args |= {
            "stiffness_nm_per_rad": first.stiffness_nm_per_rad,
            "damping_nm_s_per_rad": first.damping_nm_s_per_rad,
        }
        if first.equilibrium_angle_deg is not None:
            mode_args["equilibrium_angle_rad"] = math.radians(first.equilibrium_angle_deg)
    if row["mode"] == ControlMode.VARIABLE_IMPEDANCE.value:
        mode_args["gait_timing"] = row["gait_timing"]
    if row["torque_signal_json"]:
        mode_args["signal"] = controller_args(_SIGNAL.validate_json(row["torque_signal_json"]))
    return mode_args


@router.post("/api/sessions/{session_id}/start")
def start_session(session_id: RowId, user: CareUser, svc: Svc) -> SessionOut:
    row = visible_session(svc, user, session_id)
    state = SessionState(row["state"])
    if state not in (SessionState.CREATED, SessionState.PAUSED):
        raise HTTPException(status_code=409, detail=f"session {session_id} is {state.value}; cannot start")
    busy = svc.store.query_one(
        "SELECT id FROM sessions WHERE state IN ('running', 'paused') AND id != ?", (session_id,)
    )
    if busy is not None:
        raise HTTPException(status_code=409, detail=f"session {busy['id']} is still open; stop it first")
    _require_device(svc, user, row)
    opened = open_on_controller(svc, user, therapy_session_name(session_id), session_id)
    if not opened.ok:
        raise HTTPException(status_code=409, detail=f"controller refused open_session: {opened.reason}")
    if state is SessionState.CREATED:
        patient = visible_patient(svc, user, row["patient_id"])
        command(
            svc,
            CommandKind.SET_LIMITS,
            {
                "torque_limit_nm": patient["torque_limit_nm"],
                "knee_min_rad": math.radians(patient["knee_min_deg"]),
                "knee_max_rad": math.radians(patient["knee_max_deg"]),
            },
            user=user,
            session_id=session_id,
        )
        controller_kind = {"kind": row["torque_controller"]}
        command(svc, CommandKind.SET_TORQUE_CONTROLLER, controller_kind, user=user, session_id=session_id)
        if row["schedule_version_id"] is not None:
            version = load_version(svc, user, row["schedule_version_id"])
            schedule = {"schedule": controller_schedule(version.phases)}
            command(svc, CommandKind.LOAD_SCHEDULE, schedule, user=user, session_id=session_id)
        mode_args = session_mode_args(svc, user, row)
        command(svc, CommandKind.SET_MODE, mode_args, user=user, session_id=session_id)
    # Record from before the enable so that the first moving sample is in the record.
    if svc.recorder is not None:
        svc.recorder.begin(session_id)
    try:
        command(svc, CommandKind.ENABLE, user=user, session_id=session_id)
    except HTTPException:
        if svc.recorder is not None and state is SessionState.CREATED:
            svc.recorder.abandon()
        raise
    kind = EventKind.START if state is SessionState.CREATED else EventKind.RESUME
    with svc.store.write() as db:
        if state is SessionState.CREATED:
            db.execute("UPDATE sessions SET started_at_unix_s = ? WHERE id = ?", [svc.clock(), session_id])
        db.execute("UPDATE sessions SET state = 'running' WHERE id = ?", [session_id])
        add_event(svc, db, session_id, kind, {}, user)
        svc.audit(db, user, f"session.{kind.value}", "session", session_id)
    return _reload(svc, session_id)


@router.post("/api/sessions/{session_id}/pause")
def pause_session(session_id: RowId, user: CareUser, svc: Svc) -> SessionOut:
    row = visible_session(svc, user, session_id)
    if row["state"] != SessionState.RUNNING.value:
        raise HTTPException(status_code=409, detail=f"session {session_id} is {row['state']}; cannot pause")
    command(svc, CommandKind.STOP, user=user, session_id=session_id)
    with svc.store.write() as db:
        db.execute("UPDATE sessions SET state = 'paused' WHERE id = ?", [session_id])
        add_event(svc, db, session_id, EventKind.PAUSE, {}, user)
        svc.audit(db, user, "session.pause", "session", session_id)
    return _reload(svc, session_id)


@router.post("/api/sessions/{session_id}/stop")
def stop_session(session_id: RowId, user: CareUser, svc: Svc) -> SessionOut:
    row = visible_session(svc, user, session_id)
    if row["state"] not in (SessionState.RUNNING.value, SessionState.PAUSED.value):
        raise HTTPException(status_code=409, detail=f"session {session_id} is {row['state']}; cannot stop")
    command(svc, CommandKind.STOP, user=user, session_id=session_id)
    command(svc, CommandKind.DISABLE, user=user, session_id=session_id)
    close_on_controller(svc, user, therapy_session_name(session_id), session_id)
    _set_state(svc, session_id, SessionState.STOPPED, stopped_at_unix_s=svc.clock())
    _finish_recording(svc, session_id)
    with svc.store.write() as db:
        add_event(svc, db, session_id, EventKind.STOP, {}, user)
        svc.audit(db, user, "session.stop", "session", session_id)
    return _reload(svc, session_id)


_ESTOP_BOOKKEEPING = threading.Lock()


def emergency_stop(svc: Services, user: User | None, reason: str) -> LinkReply:
    """Quick stop of the device first, bookkeeping after; an open session ends as aborted."""
    reply = svc.link.estop(reason) if svc.link is not None else LinkReply(False, "controller not connected")
    # The console sends its stop over the live socket and over HTTP at once: only the first to
    # find the session open ends it and its recording (the second found "not recording": a 500).
    with _ESTOP_BOOKKEEPING:
        open_row = svc.store.query_one("SELECT id FROM sessions WHERE state IN ('running', 'paused')")
        if open_row is not None:
            session_id = int(open_row["id"])
            _set_state(svc, session_id, SessionState.ABORTED, stopped_at_unix_s=svc.clock())
            with svc.store.write() as db:
                detail = {"reason": reason, "device_ok": reply.ok}
                add_event(svc, db, session_id, EventKind.ESTOP, detail, user)
            _finish_recording(svc, session_id)
            # The aborted session ends on the controller too: nothing moves until a new one opens.
            close_on_controller(svc, user, therapy_session_name(session_id), session_id)
    with svc.store.write() as db:
        svc.audit(
            db, user, "estop", "session" if open_row else "device", int(open_row["id"]) if open_row else None
        )
    return reply


@router.post("/api/sessions/{session_id}/estop")
def estop_session(session_id: RowId, user: CareUser, svc: Svc, body: EstopIn | None = None) -> SessionOut:
    visible_session(svc, user, session_id)
    reply = emergency_stop(svc, user, body.reason if body else "emergency stop from the console")
    if not reply.ok:
        raise HTTPException(
            status_code=503, detail=f"emergency stop not confirmed by the controller: {reply.reason}"
        )
    return _reload(svc, session_id)


@router.post("/api/sessions/{session_id}/impedance")
def change_impedance(session_id: RowId, body: ImpedanceChange, user: CareUser, svc: Svc) -> SessionOut:
    row = visible_session(svc, user, session_id)
    if row["state"] not in (SessionState.RUNNING.value, SessionState.PAUSED.value):
        raise HTTPException(status_code=409, detail=f"session {session_id} is {row['state']}; not live")
    command(svc, CommandKind.SET_IMPEDANCE, body.model_dump(), user=user, session_id=session_id)
    with svc.store.write() as db:
        add_event(svc, db, session_id, EventKind.SCHEDULE_CHANGE, body.model_dump(), user)
        svc.audit(db, user, "schedule.live_change", "session", session_id)
    return _reload(svc, session_id)


def _events(svc: Services, session_id: int) -> list[EventOut]:
    rows = svc.store.query_all("SELECT * FROM session_events WHERE session_id = ? ORDER BY id", (session_id,))
    return [
        EventOut(
            id=r["id"],
            session_id=r["session_id"],
            at_unix_s=r["at_unix_s"],
            kind=EventKind(r["kind"]),
            detail=json.loads(r["detail_json"]),
            account_id=r["account_id"],
        )
        for r in rows
    ]


@router.get("/api/sessions/{session_id}/events")
def list_events(session_id: RowId, user: CareUser, svc: Svc) -> list[EventOut]:
    visible_session(svc, user, session_id)
    svc.audit_now(user, "session.events.read", "session", session_id)
    return _events(svc, session_id)


@router.post("/api/sessions/{session_id}/events", status_code=201)
def add_note(session_id: RowId, body: NoteIn, user: CareUser, svc: Svc) -> list[EventOut]:
    visible_session(svc, user, session_id)
    with svc.store.write() as db:
        add_event(svc, db, session_id, EventKind.NOTE, {"text": body.text}, user)
        svc.audit(db, user, "session.note", "session", session_id)
    return _events(svc, session_id)


def session_metrics(svc: Services, session_id: int) -> dict[str, Any]:
    stored = svc.store.query_one(
        "SELECT metrics_json FROM session_metrics WHERE session_id = ?", (session_id,)
    )
    if stored is not None:
        metrics: dict[str, Any] = json.loads(stored["metrics_json"])
        return metrics
    conn = svc.store.reader()
    try:
        return compute_metrics(conn, session_id)
    finally:
        conn.close()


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
