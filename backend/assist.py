"""Assist-as-needed in a live variable-impedance session (controller ASSIST, controller/assist/):
start it with the therapist's per-phase bounds, freeze, resume, reset or stop it, and follow the
support per phase. Each command is recorded with the session (backend/sessions.py command); each
adaptation the controller made is added to the session's events as a schedule change with its
tracking error, the error the update used and the effort when the console follows the assist
(GET), once per change."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from fastapi import APIRouter
from pydantic import BaseModel, ConfigDict, Field, StrictFloat

from backend.context import CareUser, RowId, Svc
from backend.live_controls import _live_row
from backend.schedules import STIFFNESS_MAX_NM_PER_RAD
from backend.session_models import EventKind
from backend.session_service import command, visible_session
from backend.session_store import add_event
from controller.contract.enums import AssistAction, GaitTiming
from controller.contract.messages import CommandKind

router = APIRouter(tags=["sessions"])


class PhaseBoundsIn(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    min_nm_per_rad: StrictFloat = Field(ge=0.0, le=STIFFNESS_MAX_NM_PER_RAD)
    max_nm_per_rad: StrictFloat = Field(ge=0.0, le=STIFFNESS_MAX_NM_PER_RAD)


class AssistIn(BaseModel):
    """Start needs one pair of bounds per phase of the session's schedule; the rest is the law's."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    action: AssistAction
    bounds: list[PhaseBoundsIn] | None = Field(default=None, min_length=1, max_length=16)
    forgetting: StrictFloat | None = Field(default=None, ge=0.5, le=1.0)
    error_gain_nm_per_rad2: StrictFloat | None = Field(default=None, ge=0.0, le=5000.0)
    max_step_nm_per_rad: StrictFloat | None = Field(default=None, ge=0.1, le=50.0)


class AssistChangeOut(BaseModel):
    cycle: int
    phase: int
    t_s: float
    from_nm_per_rad: float
    to_nm_per_rad: float
    #: The phase's whole rms tracking error in the cycle, rad.
    rms_error_rad: float
    #: What the update used: the rms error over the ticks the orthosis pulled the knee along, rad.
    assisted_error_rad: float
    mean_effort_nm: float


class AssistOut(BaseModel):
    active: bool
    frozen: bool = False
    cycle: int = 0
    #: The support per phase now, N m/rad.
    stiffness_nm_per_rad: list[float] = []
    bounds: list[list[float]] = []
    changes: int = 0
    #: Cycles the law left as they were: the walk not steady, or the spring off in them.
    unsteady_cycles: int = 0
    recent_changes: list[AssistChangeOut] = []
    #: The session follows the patient's pace (online gait timing), and whether it has found it:
    #: until then the spring waits, so there is no support to adapt.
    follows_pace: bool = False
    pace_locked: bool = False


def _status(data: Mapping[str, Any]) -> AssistOut:
    return AssistOut.model_validate(
        {
            **(data.get("assist") or {"active": False}),
            "follows_pace": data.get("gait_timing") == GaitTiming.ONLINE.value,
            "pace_locked": data.get("pace_locked") is True,
        }
    )


@router.post("/api/sessions/{session_id}/assist")
def assist(session_id: RowId, body: AssistIn, user: CareUser, svc: Svc) -> AssistOut:
    _live_row(svc, user, session_id)
    args: dict[str, Any] = body.model_dump(exclude_none=True, mode="json")
    if body.bounds is not None:
        args["bounds"] = [[b.min_nm_per_rad, b.max_nm_per_rad] for b in body.bounds]
    reply = command(svc, CommandKind.ASSIST, args, user=user, session_id=session_id)
    svc.audit_now(user, f"session.assist.{body.action.value}", "session", session_id)
    return _status(reply.data)


@router.get("/api/sessions/{session_id}/assist")
def assist_status(session_id: RowId, user: CareUser, svc: Svc) -> AssistOut:
    """The support per phase now and the latest changes; new changes go into the session's events."""
    visible_session(svc, user, session_id)
    out = _status(command(svc, CommandKind.STATUS).data)
    if out.recent_changes:
        seen = {
            (r["cycle"], r["phase"])
            for r in svc.store.query_all(
                "SELECT json_extract(detail_json, '$.cycle') AS cycle, json_extract(detail_json, '$.phase')"
                " AS phase FROM session_events WHERE session_id = ? AND kind = ?"
                " AND json_extract(detail_json, '$.assist') = 1",
                (session_id, EventKind.SCHEDULE_CHANGE.value),
            )
        }
        new = [c for c in out.recent_changes if (c.cycle, c.phase) not in seen]
        if new:
            with svc.store.write() as db:
                for c in new:
                    add_event(
                        svc, db, session_id, EventKind.SCHEDULE_CHANGE, {"assist": 1, **c.model_dump()}, None
                    )
    return out
