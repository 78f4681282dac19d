"""What the session routes do beyond reading their input: who may see a session, the checks of a
new one, the controller's commands (recorded), the start's configuration, the end of a recording,
the emergency stop and the metrics."""

from __future__ import annotations

import math
import threading
from typing import Any

from fastapi import HTTPException

from backend import session_store as store
from backend.context import Role, Services, User, visible_patient
from backend.controller_session import (
    close_on_controller,
    open_on_controller,
    record_command,
    reported_device,
    therapy_session_name,
)
from backend.device_link import LinkReply
from backend.metrics import compute_metrics
from backend.sample_store import compact, summarise_overview
from backend.schedules import controller_schedule, load_version
from backend.session_models import _SIGNAL, EventKind, SessionCreate, SessionOut, SessionState, session_out
from backend.torque_signal import controller_args
from controller.contract.enums import ONLINE_TIMING_MODE, ControlMode, DeviceKind, GaitTiming
from controller.contract.messages import CommandKind


def unprocessable(field: str, kind: str, msg: str) -> HTTPException:
    """A 422 shaped like FastAPI's own: the field's location in the body, a type and a message."""
    return HTTPException(
        status_code=422, detail=[{"loc": ["body", *field.split(".")], "type": kind, "msg": msg}]
    )


def visible_session(svc: Services, user: User, session_id: int) -> dict[str, Any]:
    """The session row if its patient is visible to this user (trainees: demo, simulated); else 404."""
    row = store.session_row(svc, session_id)
    if row is None:
        raise HTTPException(status_code=404, detail=f"session {session_id} not found")
    try:
        visible_patient(svc, user, row["patient_id"], include_deleted=True)
    except HTTPException as exc:
        raise HTTPException(status_code=404, detail=f"session {session_id} not found") from exc
    if user.role is Role.TRAINEE and row["device_kind"] != DeviceKind.SIMULATED.value:
        raise HTTPException(status_code=404, detail=f"session {session_id} not found")
    return row


def reload(svc: Services, session_id: int) -> SessionOut:
    row = store.session_row(svc, session_id)
    assert row is not None
    return session_out(row)


def check_new_session(svc: Services, user: User, body: SessionCreate, patient: dict[str, Any]) -> None:
    """What a new session's fields must agree on, with the patient and the user; 422/403 otherwise."""
    if body.mode is ControlMode.TORQUE_TRACKING:
        if body.signal is None:
            raise unprocessable(
                "signal", "missing", "signal (sine, chirp or step) is required for mode torque_tracking"
            )
        if body.signal.peak_nm() > patient["torque_limit_nm"]:
            raise unprocessable(
                "signal.amplitude_nm",
                "less_than_equal",
                f"signal peak {body.signal.peak_nm():g} N m exceeds the patient's torque limit"
                f" {patient['torque_limit_nm']:g} N m",
            )
    elif body.signal is not None:
        raise unprocessable(
            "signal", "extra_forbidden", f"signal is only for mode torque_tracking, not {body.mode.value}"
        )
    if body.gait_timing is not GaitTiming.TRAJECTORY and body.mode is not ONLINE_TIMING_MODE:
        raise unprocessable(
            "gait_timing",
            "extra_forbidden",
            f"gait_timing {body.gait_timing.value} is only for mode variable_impedance,"
            f" not {body.mode.value}",
        )
    if user.role is Role.TRAINEE and body.device is not DeviceKind.SIMULATED:
        raise HTTPException(status_code=403, detail="trainees may only use the simulated device")
    if body.device is DeviceKind.REAL and not body.device_serial.strip():
        raise unprocessable("device_serial", "missing", "device_serial is required for a real device")
    version_id = body.schedule_version_id
    if version_id is not None:
        try:
            version = load_version(svc, user, version_id)
        except HTTPException as exc:
            raise unprocessable(
                "schedule_version_id", "not_found", f"schedule version {version_id} does not exist"
            ) from exc
        if version.patient_id != body.patient_id:
            raise unprocessable(
                "schedule_version_id",
                "wrong_patient",
                f"schedule version {version_id} belongs to another patient",
            )
    elif body.mode in (ControlMode.VARIABLE_IMPEDANCE, ControlMode.FIXED_IMPEDANCE):
        raise unprocessable(
            "schedule_version_id", "missing", f"schedule_version_id is required for mode {body.mode.value}"
        )


def patient_limit_args(patient: dict[str, Any]) -> dict[str, float]:
    """SET_LIMITS arguments from a patient row: the patient's torque limit and knee range."""
    return {
        "torque_limit_nm": patient["torque_limit_nm"],
        "knee_min_rad": math.radians(patient["knee_min_deg"]),
        "knee_max_rad": math.radians(patient["knee_max_deg"]),
    }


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


def require_device(svc: Services, user: User, row: dict[str, Any]) -> None:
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


def finish_recording(svc: Services, session_id: int, reason: str = "") -> None:
    """Close the session's record, store its overview and metrics, and compact it."""
    recorder = svc.recorder
    if recorder is not None and recorder.session_id == session_id:
        recorder.finish(reason=reason)
    else:
        with svc.store.write() as db:
            store.close_recording(db, session_id, reason)
    with svc.store.write() as db:
        summarise_overview(db, session_id)
    conn = svc.store.reader()
    try:
        metrics = compute_metrics(conn, session_id)
    finally:
        conn.close()
    with svc.store.write() as db:
        store.store_metrics(db, session_id, metrics, svc.clock())
    # The record is closed: its 100 ms blocks are merged in the background (exports then decode a
    # few large ones); the therapist's "finish" does not wait for it (backend/compaction.py).
    if svc.compactor is not None:
        svc.compactor.submit(session_id)
    else:
        compact(svc.store, session_id)


_ESTOP_BOOKKEEPING = threading.Lock()


def emergency_stop(svc: Services, user: User | None, reason: str) -> LinkReply:
    """Quick stop of the device first, bookkeeping after; an open session ends as aborted."""
    reply = svc.link.estop(reason) if svc.link is not None else LinkReply(False, "controller not connected")
    # The console sends its stop over the live socket and over HTTP at once: only the first to
    # find the session open ends it and its recording (the second found "not recording": a 500).
    with _ESTOP_BOOKKEEPING:
        open_row = store.open_session(svc)
        if open_row is not None:
            session_id = int(open_row["id"])
            store.set_state(svc, session_id, SessionState.ABORTED, stopped_at_unix_s=svc.clock())
            with svc.store.write() as db:
                detail = {"reason": reason, "device_ok": reply.ok}
                store.add_event(svc, db, session_id, EventKind.ESTOP, detail, user)
            finish_recording(svc, session_id)
            # The aborted session ends on the controller too: nothing moves until a new one opens.
            close_on_controller(svc, user, therapy_session_name(session_id), session_id)
    with svc.store.write() as db:
        svc.audit(
            db, user, "estop", "session" if open_row else "device", int(open_row["id"]) if open_row else None
        )
    return reply


def session_metrics(svc: Services, session_id: int) -> dict[str, Any]:
    """The metrics stored when the session ended, or computed now for one still open."""
    stored = store.stored_metrics(svc, session_id)
    if stored is not None:
        return stored
    conn = svc.store.reader()
    try:
        return compute_metrics(conn, session_id)
    finally:
        conn.close()


def start_on_controller(svc: Services, user: User, row: dict[str, Any], *, first: bool) -> None:
    """Open the session on the controller, configure it at the first start (limits, torque
    controller, schedule, mode) and enable; the recording begins just before the enable."""
    session_id = int(row["id"])
    require_device(svc, user, row)
    opened = open_on_controller(svc, user, therapy_session_name(session_id), session_id)
    if not opened.ok:
        raise HTTPException(status_code=409, detail=f"controller refused open_session: {opened.reason}")
    # The patient's limits at every start, a resume too: whatever ran on the device meanwhile (an
    # assessment sends its patient's) the session moves within its own patient's.
    # (A resume of a session whose patient's record was deleted meanwhile still finds them.)
    patient = visible_patient(svc, user, row["patient_id"], include_deleted=not first)
    command(svc, CommandKind.SET_LIMITS, patient_limit_args(patient), user=user, session_id=session_id)
    if first:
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
        if svc.recorder is not None and first:
            svc.recorder.abandon()
        raise
