"""Live controls of a running session that work in its mode: the schedule's stiffness scaled by a
percentage, a switch to transparent walking or to holding the knee and back to the session's own
mode. Each is sent to the controller (which checks it again) and recorded as a session event."""

from __future__ import annotations

from enum import StrEnum
from typing import Any

from fastapi import APIRouter, HTTPException
from pydantic import BaseModel, ConfigDict, Field

from backend.context import CareUser, RowId, Svc
from backend.schedules import STIFFNESS_MAX_NM_PER_RAD, controller_schedule, load_version
from backend.session_models import EventKind, SessionOut, SessionState, session_out
from backend.session_service import command, session_mode_args, visible_session
from backend.session_store import add_event
from controller.contract.enums import ControlMode
from controller.contract.messages import CommandKind

router = APIRouter(tags=["sessions"])

#: How far a therapist may scale the schedule's stiffness during a session, percent of it.
SCALE_MIN_PERCENT = 10.0
SCALE_MAX_PERCENT = 150.0


class LiveMode(StrEnum):
    """What the therapist may switch a running session to."""

    SESSION = "session"  # the session's own mode (its schedule, its pace)
    TRANSPARENT = "transparent"  # the orthosis follows the leg
    HOLD = "position_hold"  # the knee is held where it is


class LiveModeIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    mode: LiveMode


class StiffnessScaleIn(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    percent: float = Field(ge=SCALE_MIN_PERCENT, le=SCALE_MAX_PERCENT)


@router.get("/api/sessions-open")
def open_sessions(user: CareUser, svc: Svc) -> list[SessionOut]:
    """Sessions running or paused that this user may see: the console's way back to them."""
    rows = svc.store.query_all(
        "SELECT id FROM sessions WHERE state IN ('running', 'paused') ORDER BY id DESC"
    )
    found = []
    for row in rows:
        try:
            found.append(session_out(visible_session(svc, user, int(row["id"]))))
        except HTTPException:
            continue  # another clinician's patient this user may not see (trainees: demo only)
    return found


def _live_row(svc: Svc, user: CareUser, session_id: int) -> dict[str, Any]:
    row = visible_session(svc, user, session_id)
    if row["state"] not in (SessionState.RUNNING.value, SessionState.PAUSED.value):
        raise HTTPException(status_code=409, detail=f"session {session_id} is {row['state']}; not live")
    return row


def _refused(field: str, msg: str) -> HTTPException:
    return HTTPException(status_code=422, detail=[{"loc": ["body", field], "type": "refused", "msg": msg}])


@router.post("/api/sessions/{session_id}/live-mode")
def switch_mode(session_id: RowId, body: LiveModeIn, user: CareUser, svc: Svc) -> SessionOut:
    row = _live_row(svc, user, session_id)
    if body.mode is LiveMode.SESSION:
        args = session_mode_args(svc, user, row)
    else:
        args = {"mode": ControlMode(body.mode.value).value}
    command(svc, CommandKind.SET_MODE, args, user=user, session_id=session_id)
    with svc.store.write() as db:
        add_event(svc, db, session_id, EventKind.MODE_CHANGE, {"mode": args["mode"]}, user)
        svc.audit(db, user, "session.mode_change", "session", session_id)
    return session_out(visible_session(svc, user, session_id))


@router.post("/api/sessions/{session_id}/stiffness-scale")
def scale_stiffness(session_id: RowId, body: StiffnessScaleIn, user: CareUser, svc: Svc) -> SessionOut:
    row = _live_row(svc, user, session_id)
    if row["mode"] != ControlMode.VARIABLE_IMPEDANCE.value or row["schedule_version_id"] is None:
        raise _refused("percent", "only a variable-impedance session follows a schedule to scale")
    version = load_version(svc, user, row["schedule_version_id"])
    factor = body.percent / 100.0
    peak = max(p.stiffness_nm_per_rad for p in version.phases) * factor
    if peak > STIFFNESS_MAX_NM_PER_RAD:
        raise _refused(
            "percent",
            f"{body.percent:g} % would give {peak:g} N·m/rad,"
            f" above the {STIFFNESS_MAX_NM_PER_RAD:g} N·m/rad limit",
        )
    schedule = controller_schedule(version.phases)
    for phase in schedule["phases"]:
        phase["stiffness_nm_per_rad"] *= factor
    command(svc, CommandKind.LOAD_SCHEDULE, {"schedule": schedule}, user=user, session_id=session_id)
    with svc.store.write() as db:
        detail = {"stiffness_scale_percent": body.percent, "schedule_version_id": version.id}
        add_event(svc, db, session_id, EventKind.SCHEDULE_CHANGE, detail, user)
        svc.audit(db, user, "schedule.live_change", "session", session_id)
    return session_out(visible_session(svc, user, session_id))
