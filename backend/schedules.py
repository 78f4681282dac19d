"""Stiffness schedules per gait phase: named, versioned per patient; a version never changes.

Limits: stiffness, damping, transition and the number of phases are the contract's
(controller/contract/limits.py, which says why each is what it is), checked here and again by the
controller; the phases are contiguous over 0..100 % of the gait cycle, no gap and no overlap.
"""

from __future__ import annotations

import json
import math
from enum import StrEnum
from typing import Any

from fastapi import APIRouter, HTTPException
from pydantic import BaseModel, ConfigDict, Field, StrictFloat, field_validator, model_validator

from backend.context import (
    CareUser,
    RowId,
    Services,
    Svc,
    User,
    visible_patient,
)
from backend.patients import KNEE_MAX_LIMIT_DEG, KNEE_MIN_LIMIT_DEG
from backend.text_fields import OneLine
from controller.contract.gait_phases import DEFAULT_TRANSITION_S
from controller.contract.limits import LIMITS

router = APIRouter(tags=["schedules"])

# The contract's limits (controller/contract/limits.py), which the controller checks again.
STIFFNESS_MAX_NM_PER_RAD = LIMITS.stiffness_nm_per_rad.high
DAMPING_MAX_NM_S_PER_RAD = LIMITS.damping_nm_s_per_rad.high
TRANSITION_MIN_S = LIMITS.transition_s.low
TRANSITION_MAX_S = LIMITS.transition_s.high
MAX_PHASES = LIMITS.schedule_phases_max
#: Rounding tolerance when checking that phases meet (percent of the gait cycle).
_CONTIGUITY_TOL_PERCENT = 1e-6


class Reference(StrEnum):
    TRAJECTORY = "trajectory"  # normal-gait knee trajectory (Kirtley 2006), CEP 2015 sec. 5.2
    EQUILIBRIUM = "equilibrium"  # a fixed equilibrium angle


class Phase(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    start_percent: StrictFloat = Field(ge=0.0, le=100.0)
    end_percent: StrictFloat = Field(ge=0.0, le=100.0)
    stiffness_nm_per_rad: StrictFloat = Field(ge=0.0, le=STIFFNESS_MAX_NM_PER_RAD)
    damping_nm_s_per_rad: StrictFloat = Field(ge=0.0, le=DAMPING_MAX_NM_S_PER_RAD)
    reference: Reference = Reference.TRAJECTORY
    equilibrium_angle_deg: StrictFloat | None = Field(
        default=None, ge=KNEE_MIN_LIMIT_DEG, le=KNEE_MAX_LIMIT_DEG
    )
    transition_s: StrictFloat = Field(default=DEFAULT_TRANSITION_S, ge=TRANSITION_MIN_S, le=TRANSITION_MAX_S)

    @model_validator(mode="after")
    def _consistent(self) -> Phase:
        if self.end_percent <= self.start_percent:
            raise ValueError(
                f"end_percent ({self.end_percent}) must be greater than start_percent ({self.start_percent})"
            )
        if self.reference is Reference.EQUILIBRIUM and self.equilibrium_angle_deg is None:
            raise ValueError("equilibrium_angle_deg is required when reference is 'equilibrium'")
        if self.reference is Reference.TRAJECTORY and self.equilibrium_angle_deg is not None:
            raise ValueError("equilibrium_angle_deg must be null when reference is 'trajectory'")
        return self


def _check_contiguous(phases: list[Phase]) -> list[Phase]:
    if phases[0].start_percent > _CONTIGUITY_TOL_PERCENT:
        raise ValueError(f"phases[0].start_percent must be 0 (got {phases[0].start_percent})")
    for i in range(1, len(phases)):
        prev_end, start = phases[i - 1].end_percent, phases[i].start_percent
        if start < prev_end - _CONTIGUITY_TOL_PERCENT:
            raise ValueError(
                f"phases[{i}].start_percent={start} overlaps phases[{i - 1}] (ends at {prev_end} %)"
            )
        if start > prev_end + _CONTIGUITY_TOL_PERCENT:
            raise ValueError(
                f"phases[{i}].start_percent={start} leaves a gap after phases[{i - 1}] (ends at {prev_end} %)"
            )
    last = len(phases) - 1
    if abs(phases[last].end_percent - 100.0) > _CONTIGUITY_TOL_PERCENT:
        raise ValueError(f"phases[{last}].end_percent must be 100 (got {phases[last].end_percent})")
    return phases


class PhasesIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    phases: list[Phase] = Field(min_length=1, max_length=MAX_PHASES)

    @field_validator("phases", mode="before")
    @classmethod
    def _counted_first(cls, phases: Any) -> Any:
        # Counted before any phase is validated: 10^5 phases would otherwise cost seconds of CPU.
        if isinstance(phases, list) and len(phases) > MAX_PHASES:
            raise ValueError(f"at most {MAX_PHASES} phases (got {len(phases)})")
        return phases

    @field_validator("phases")
    @classmethod
    def _contiguous(cls, phases: list[Phase]) -> list[Phase]:
        return _check_contiguous(phases)


class ScheduleCreate(PhasesIn):
    name: OneLine = Field(min_length=1, max_length=80)


class VersionOut(BaseModel):
    id: int
    schedule_id: int
    patient_id: int
    name: str
    version: int
    phases: list[Phase]
    created_by: int
    created_at_unix_s: float


class VersionRef(BaseModel):
    id: int
    version: int
    created_at_unix_s: float


class ScheduleOut(BaseModel):
    id: int
    patient_id: int
    name: str
    latest: VersionOut
    versions: list[VersionRef]


class Template(BaseModel):
    key: str
    name: str
    description: str
    phases: list[Phase]


def _two_phase(stance: float, swing: float) -> list[Phase]:
    # Stance ends at about 60 % of the gait cycle (Perry 1992).
    return [
        Phase(start_percent=0, end_percent=60, stiffness_nm_per_rad=stance, damping_nm_s_per_rad=0),
        Phase(start_percent=60, end_percent=100, stiffness_nm_per_rad=swing, damping_nm_s_per_rad=0),
    ]


TEMPLATES: tuple[Template, ...] = (
    Template(
        key="cep2015_variable",
        name="Variable impedance (CEP 2015)",
        description="stance 100 N m/rad, swing 25 N m/rad, no damping, normal-gait trajectory "
        "(CEP 2015 sec. 5.2)",
        phases=_two_phase(100.0, 25.0),
    ),
    Template(
        key="low_fixed",
        name="Low fixed impedance",
        description="20 N m/rad over the whole cycle (CEP 2015 sec. 5.2)",
        phases=[Phase(start_percent=0, end_percent=100, stiffness_nm_per_rad=20.0, damping_nm_s_per_rad=0)],
    ),
    Template(
        key="high_fixed",
        name="High fixed impedance",
        description="100 N m/rad over the whole cycle (CEP 2015 sec. 5.2)",
        phases=[Phase(start_percent=0, end_percent=100, stiffness_nm_per_rad=100.0, damping_nm_s_per_rad=0)],
    ),
    Template(
        key="transparent",
        name="Transparent",
        description="zero impedance: the device follows the leg (CEP 2015 Fig. 18)",
        phases=[Phase(start_percent=0, end_percent=100, stiffness_nm_per_rad=0.0, damping_nm_s_per_rad=0)],
    ),
)


def controller_schedule(phases: list[Phase]) -> dict[str, Any]:
    """The schedule as the controller's LOAD_SCHEDULE takes it (controller/control/schedule.py,
    `StiffnessSchedule.from_dict`): percent of the gait cycle, angles in rad."""
    return {
        "phases": [
            {
                "start_percent": p.start_percent,
                "end_percent": p.end_percent,
                "stiffness_nm_per_rad": p.stiffness_nm_per_rad,
                "damping_nm_s_per_rad": p.damping_nm_s_per_rad,
                "reference": p.reference.value,
                "equilibrium_angle_rad": None
                if p.equilibrium_angle_deg is None
                else math.radians(p.equilibrium_angle_deg),
                "transition_s": p.transition_s,
            }
            for p in phases
        ]
    }


def _version_out(row: dict[str, Any]) -> VersionOut:
    phases = [Phase.model_validate(p) for p in json.loads(row["phases_json"])]
    return VersionOut(
        id=row["id"],
        schedule_id=row["schedule_id"],
        patient_id=row["patient_id"],
        name=row["name"],
        version=row["version"],
        phases=phases,
        created_by=row["created_by"],
        created_at_unix_s=row["created_at_unix_s"],
    )


_VERSION_SQL = (
    "SELECT v.*, s.patient_id, s.name FROM schedule_versions v JOIN schedules s ON s.id = v.schedule_id"
)


def load_version(svc: Services, user: User, version_id: int) -> VersionOut:
    """A schedule version the user may see (through its patient), or 404."""
    row = svc.store.query_one(f"{_VERSION_SQL} WHERE v.id = ?", (version_id,))
    if row is None:
        raise HTTPException(status_code=404, detail=f"schedule version {version_id} not found")
    try:
        visible_patient(svc, user, row["patient_id"], include_deleted=True)
    except HTTPException as exc:
        raise HTTPException(status_code=404, detail=f"schedule version {version_id} not found") from exc
    return _version_out(row)


def _schedule_out(svc: Services, schedule_id: int) -> ScheduleOut:
    rows = svc.store.query_all(f"{_VERSION_SQL} WHERE v.schedule_id = ? ORDER BY v.version", (schedule_id,))
    latest = _version_out(rows[-1])
    return ScheduleOut(
        id=schedule_id,
        patient_id=latest.patient_id,
        name=latest.name,
        latest=latest,
        versions=[
            VersionRef(id=r["id"], version=r["version"], created_at_unix_s=r["created_at_unix_s"])
            for r in rows
        ],
    )


def _phases_json(phases: list[Phase]) -> str:
    return json.dumps([p.model_dump(mode="json") for p in phases])


@router.get("/api/schedule-templates")
def list_templates(user: CareUser) -> list[Template]:
    return list(TEMPLATES)


@router.get("/api/patients/{patient_id}/schedules")
def list_schedules(patient_id: RowId, user: CareUser, svc: Svc) -> list[ScheduleOut]:
    visible_patient(svc, user, patient_id, include_deleted=True)
    ids = svc.store.query_all("SELECT id FROM schedules WHERE patient_id = ? ORDER BY id", (patient_id,))
    svc.audit_now(user, "schedule.list", "patient", patient_id)
    return [_schedule_out(svc, r["id"]) for r in ids]


@router.post("/api/patients/{patient_id}/schedules", status_code=201)
def create_schedule(patient_id: RowId, body: ScheduleCreate, user: CareUser, svc: Svc) -> ScheduleOut:
    visible_patient(svc, user, patient_id)
    now = svc.clock()
    with svc.store.write() as db:
        cursor = db.execute(
            "INSERT INTO schedules (patient_id, name, created_by, created_at_unix_s) VALUES (?, ?, ?, ?)",
            [patient_id, body.name, user.id, now],
        )
        schedule_id = int(cursor.lastrowid or 0)
        db.execute(
            "INSERT INTO schedule_versions (schedule_id, version, phases_json, created_by,"
            " created_at_unix_s) VALUES (?, 1, ?, ?, ?)",
            [schedule_id, _phases_json(body.phases), user.id, now],
        )
        svc.audit(db, user, "schedule.create", "schedule", schedule_id)
    return _schedule_out(svc, schedule_id)


def _visible_schedule(svc: Services, user: User, schedule_id: int) -> dict[str, Any]:
    row = svc.store.query_one("SELECT * FROM schedules WHERE id = ?", (schedule_id,))
    if row is None:
        raise HTTPException(status_code=404, detail=f"schedule {schedule_id} not found")
    try:
        visible_patient(svc, user, row["patient_id"], include_deleted=True)
    except HTTPException as exc:
        raise HTTPException(status_code=404, detail=f"schedule {schedule_id} not found") from exc
    return row


@router.get("/api/schedules/{schedule_id}")
def get_schedule(schedule_id: RowId, user: CareUser, svc: Svc) -> ScheduleOut:
    _visible_schedule(svc, user, schedule_id)
    svc.audit_now(user, "schedule.read", "schedule", schedule_id)
    return _schedule_out(svc, schedule_id)


@router.post("/api/schedules/{schedule_id}/versions", status_code=201)
def add_version(schedule_id: RowId, body: PhasesIn, user: CareUser, svc: Svc) -> VersionOut:
    row = _visible_schedule(svc, user, schedule_id)
    visible_patient(svc, user, row["patient_id"])  # no edits on a deleted patient
    with svc.store.write() as db:
        latest = next(
            iter(
                db.query(
                    "SELECT MAX(version) AS v FROM schedule_versions WHERE schedule_id = ?", [schedule_id]
                )
            )
        )["v"]
        cursor = db.execute(
            "INSERT INTO schedule_versions (schedule_id, version, phases_json, created_by,"
            " created_at_unix_s) VALUES (?, ?, ?, ?, ?)",
            [schedule_id, latest + 1, _phases_json(body.phases), user.id, svc.clock()],
        )
        version_id = int(cursor.lastrowid or 0)
        svc.audit(db, user, "schedule.edit", "schedule_version", version_id)
    return load_version(svc, user, version_id)


@router.get("/api/schedule-versions/{version_id}")
def get_version(version_id: RowId, user: CareUser, svc: Svc) -> VersionOut:
    out = load_version(svc, user, version_id)
    svc.audit_now(user, "schedule.read", "schedule_version", version_id)
    return out
