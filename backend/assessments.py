"""Knee assessments of a seated patient (controller ASSESS, controller/assess/): start one for a
patient within the patient's limits, follow its progress, store its result with the patient and
its date, list them, and propose a schedule from one (backend/schedule_proposal.py).

The patient's torque limit and knee range are sent first (SET_LIMITS, as a session does), and the
leg's gravity moment comes from the record's body mass and height. A row is made when the
assessment starts; whoever asks after it has ended (the console polls) completes the row with the
controller's result or reason, once."""

from __future__ import annotations

import json
from typing import Any

from fastapi import APIRouter, HTTPException
from pydantic import BaseModel, ConfigDict, Field, StrictFloat

from backend.context import CareUser, RowId, Services, Svc, User, visible_patient
from backend.controller_session import open_therapy_session
from backend.device import _device_kind, _take_device
from backend.schedule_proposal import ProposedSchedule, propose
from backend.session_service import command, patient_limit_args
from backend.session_store import session_row
from controller.contract.anthropometry import SHANK_LENGTH_PER_HEIGHT
from controller.contract.enums import AssessmentKind, TestState
from controller.contract.messages import CommandKind

router = APIRouter(tags=["assessments"])


class AssessmentIn(BaseModel):
    """What to assess; omitted values are the protocol's defaults. The controller checks again."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    kind: AssessmentKind
    slow_speed_deg_per_s: StrictFloat | None = Field(default=None, ge=1.0, le=20.0)
    rom_resistance_nm: StrictFloat | None = Field(default=None, ge=0.5, le=15.0)
    torque_cap_nm: StrictFloat | None = Field(default=None, ge=1.0, le=15.0)
    speeds_deg_per_s: list[StrictFloat] | None = Field(default=None, min_length=3, max_length=6)


class AssessmentOut(BaseModel):
    id: int
    patient_id: int
    kind: AssessmentKind
    state: TestState
    #: 0..1 while it runs (the controller's), 1 once it has ended.
    progress: float
    message: str
    protocol: dict[str, Any]
    #: The figures (range of motion, passive stiffness, velocity resistance) once it succeeded.
    result: dict[str, Any] | None
    device_kind: str
    created_by: int
    started_at_unix_s: float
    finished_at_unix_s: float | None


def _out(row: dict[str, Any], progress: float | None = None) -> AssessmentOut:
    done = row["state"] != TestState.RUNNING.value
    return AssessmentOut(
        id=row["id"],
        patient_id=row["patient_id"],
        kind=AssessmentKind(row["kind"]),
        state=TestState(row["state"]),
        progress=1.0 if done else (progress or 0.0),
        message=row["message"],
        protocol=json.loads(row["protocol_json"]),
        result=json.loads(row["result_json"]) if row["result_json"] else None,
        device_kind=row["device_kind"],
        created_by=row["created_by"],
        started_at_unix_s=row["started_at_unix_s"],
        finished_at_unix_s=row["finished_at_unix_s"],
    )


def _row(svc: Services, user: User, assessment_id: int) -> dict[str, Any]:
    row = svc.store.query_one("SELECT * FROM assessments WHERE id = ?", (assessment_id,))
    if row is None:
        raise HTTPException(status_code=404, detail=f"assessment {assessment_id} not found")
    try:
        visible_patient(svc, user, row["patient_id"], include_deleted=True)
    except HTTPException as exc:
        raise HTTPException(status_code=404, detail=f"assessment {assessment_id} not found") from exc
    return row


def _follow(svc: Services, row: dict[str, Any]) -> AssessmentOut:
    """A running row: the controller's progress, or the row completed once the controller is done."""
    if row["state"] != TestState.RUNNING.value or svc.link is None:
        return _out(row)
    status = command(svc, CommandKind.STATUS).data.get("assessment", {})
    if status.get("state") == TestState.RUNNING.value:
        return _out(row | {"message": str(status.get("message", ""))}, float(status.get("progress", 0.0)))
    result: dict[str, Any] | None = None
    if status.get("state") == TestState.SUCCEEDED.value and status.get("has_result"):
        found = command(svc, CommandKind.ASSESS, {"result": True}).data.get("result")
        if isinstance(found, dict) and float(found.get("finished_unix_s", 0.0)) >= row["started_at_unix_s"]:
            result = found
    state = TestState.SUCCEEDED if result is not None else TestState.FAILED
    message = str(status.get("message", "")) or "the controller no longer runs this assessment"
    with svc.store.write() as db:
        # Completed once: a concurrent poll that got here first wins.
        db.execute(
            "UPDATE assessments SET state = ?, message = ?, result_json = ?, finished_at_unix_s = ?"
            " WHERE id = ? AND state = 'running'",
            [state.value, message, json.dumps(result) if result else None, svc.clock(), row["id"]],
        )
        svc.audit(db, None, f"assessment.{state.value}", "assessment", row["id"])
    fresh = svc.store.query_one("SELECT * FROM assessments WHERE id = ?", (row["id"],))
    assert fresh is not None
    return _out(fresh)


def _no_other_patients_session(svc: Services, patient_id: int) -> None:
    """An assessment runs in the open therapy session, if any (backend/controller_session.py), so it
    is for that session's patient only: another patient's limits must not reach it."""
    session_id = open_therapy_session(svc)
    if session_id is None:
        return
    row = session_row(svc, session_id)
    if row is not None and int(row["patient_id"]) != patient_id:
        raise HTTPException(
            status_code=409,
            detail=f"session {session_id} of another patient is open: finish it before assessing them",
        )


@router.post("/api/patients/{patient_id}/assessments", status_code=201)
def start_assessment(patient_id: RowId, body: AssessmentIn, user: CareUser, svc: Svc) -> AssessmentOut:
    """Start an assessment of this patient, seated in the orthosis, within the patient's limits."""
    patient = visible_patient(svc, user, patient_id)
    _no_other_patients_session(svc, patient_id)
    running = svc.store.query_one("SELECT id FROM assessments WHERE state = 'running'")
    if running is not None:
        _follow(svc, _row(svc, user, running["id"]))
    _take_device(svc, user)
    command(
        svc,
        CommandKind.SET_LIMITS,
        patient_limit_args(patient),
        user=user,
    )
    args: dict[str, Any] = {
        **body.model_dump(exclude_none=True, mode="json"),
        "body_mass_kg": patient["body_mass_kg"],
        "shank_length_m": SHANK_LENGTH_PER_HEIGHT * patient["height_m"],
    }
    command(svc, CommandKind.ASSESS, args, user=user)
    kind = _device_kind(svc)
    with svc.store.write() as db:
        cursor = db.execute(
            "INSERT INTO assessments (patient_id, kind, state, message, protocol_json, device_kind,"
            " created_by, started_at_unix_s) VALUES (?, ?, 'running', 'starting', ?, ?, ?, ?)",
            [
                patient_id,
                body.kind.value,
                json.dumps(args),
                kind.value if kind else "real",
                user.id,
                svc.clock(),
            ],
        )
        assessment_id = int(cursor.lastrowid or 0)
        svc.audit(db, user, f"assessment.start.{body.kind.value}", "assessment", assessment_id)
    return _out(_row(svc, user, assessment_id))


@router.get("/api/assessments/{assessment_id}")
def get_assessment(assessment_id: RowId, user: CareUser, svc: Svc) -> AssessmentOut:
    """Progress while it runs; its figures once it has succeeded."""
    return _follow(svc, _row(svc, user, assessment_id))


@router.get("/api/patients/{patient_id}/assessments")
def list_assessments(patient_id: RowId, user: CareUser, svc: Svc) -> list[AssessmentOut]:
    """This patient's assessments, oldest first (the progress plot's order)."""
    visible_patient(svc, user, patient_id, include_deleted=True)
    rows = svc.store.query_all(
        "SELECT * FROM assessments WHERE patient_id = ? ORDER BY started_at_unix_s, id", (patient_id,)
    )
    svc.audit_now(user, "assessment.list", "patient", patient_id)
    return [_out(r) for r in rows]


@router.get("/api/assessments/{assessment_id}/proposed-schedule")
def proposed_schedule(assessment_id: RowId, user: CareUser, svc: Svc) -> ProposedSchedule:
    """Stiffness and damping per gait phase from this assessment, each with its rule; saving it is
    the schedules' own path (a new schedule or a new version, audited there)."""
    row = _row(svc, user, assessment_id)
    if row["state"] != TestState.SUCCEEDED.value or not row["result_json"]:
        raise HTTPException(
            status_code=409, detail=f"assessment {assessment_id} has no result to propose from"
        )
    patient = visible_patient(svc, user, row["patient_id"], include_deleted=True)
    return propose(assessment_id, json.loads(row["result_json"]), float(patient["torque_limit_nm"]))
