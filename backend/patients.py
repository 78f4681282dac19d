"""Patients: identity and the clinical fields a therapist needs; search; soft delete.

Range-of-motion and torque limits must lie inside what the orthosis can do (the device limits of
controller/settings.py: knee -0.09..2.0 rad, 15 N m assistance from CEP 2015 sec. 2).
"""

from __future__ import annotations

import datetime as dt
import math
from enum import StrEnum
from typing import Any

from fastapi import APIRouter, HTTPException, Query
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    StrictBool,
    StrictFloat,
    ValidationError,
    field_validator,
    model_validator,
)

from backend.context import (
    AdminUser,
    CareUser,
    Role,
    RowId,
    Svc,
    User,
    visible_patient,
)
from backend.limits import limits_from_controller
from backend.search_fold import matches
from backend.text_fields import FreeText, OneLine
from controller.contract.limits import LIMITS

DEVICE_KNEE_MIN_RAD = LIMITS.knee_angle_rad.low
DEVICE_KNEE_MAX_RAD = LIMITS.knee_angle_rad.high
DEVICE_TORQUE_LIMIT_NM = LIMITS.torque_limit_nm.high

router = APIRouter(prefix="/api/patients", tags=["patients"])

# Rounded inwards to 0.1 deg, so that a limit in degrees never lies outside the device's range in rad.
KNEE_MIN_LIMIT_DEG = math.ceil(math.degrees(DEVICE_KNEE_MIN_RAD) * 10) / 10  # -5.1 deg
KNEE_MAX_LIMIT_DEG = math.floor(math.degrees(DEVICE_KNEE_MAX_RAD) * 10) / 10  # 114.5 deg


class Sex(StrEnum):
    FEMALE = "female"
    MALE = "male"
    OTHER = "other"


class TreatedSide(StrEnum):
    LEFT = "left"
    RIGHT = "right"


class PatientIn(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    record_number: OneLine = Field(min_length=1, max_length=40)
    first_name: OneLine = Field(min_length=1, max_length=100)
    last_name: OneLine = Field(min_length=1, max_length=100)
    birth_date: dt.date
    sex: Sex
    body_mass_kg: StrictFloat = Field(ge=20.0, le=250.0)
    height_m: StrictFloat = Field(ge=0.5, le=2.5)
    treated_side: TreatedSide
    diagnosis: FreeText = Field(default="", max_length=2000)
    notes: FreeText = Field(default="", max_length=10000)
    knee_min_deg: StrictFloat = Field(default=0.0, ge=KNEE_MIN_LIMIT_DEG, le=KNEE_MAX_LIMIT_DEG)
    knee_max_deg: StrictFloat = Field(default=70.0, ge=KNEE_MIN_LIMIT_DEG, le=KNEE_MAX_LIMIT_DEG)
    torque_limit_nm: StrictFloat = Field(default=10.0, gt=0.0, le=DEVICE_TORQUE_LIMIT_NM)
    #: A demo patient is shown to trainees. Set at creation; changed later by an admin only.
    is_demo: StrictBool = False

    @field_validator("birth_date")
    @classmethod
    def _plausible_birth(cls, value: dt.date) -> dt.date:
        if not dt.date(1900, 1, 1) <= value <= dt.date.today():
            raise ValueError("birth_date must lie between 1900-01-01 and today")
        return value

    @model_validator(mode="after")
    def _range_ordered(self) -> PatientIn:
        if self.knee_min_deg >= self.knee_max_deg:
            raise ValueError(
                f"knee_min_deg ({self.knee_min_deg}) must be below knee_max_deg ({self.knee_max_deg})"
            )
        return self


class PatientPatch(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    """Only the fields sent change; a field sent as null is left as it is. `is_demo` may be sent
    only unchanged (an admin changes it: PUT /api/patients/{id}/demo)."""

    record_number: OneLine | None = Field(default=None, min_length=1, max_length=40)
    first_name: OneLine | None = Field(default=None, min_length=1, max_length=100)
    last_name: OneLine | None = Field(default=None, min_length=1, max_length=100)
    birth_date: dt.date | None = None
    sex: Sex | None = None
    body_mass_kg: StrictFloat | None = Field(default=None, ge=20.0, le=250.0)
    height_m: StrictFloat | None = Field(default=None, ge=0.5, le=2.5)
    treated_side: TreatedSide | None = None
    diagnosis: FreeText | None = Field(default=None, max_length=2000)
    notes: FreeText | None = Field(default=None, max_length=10000)
    knee_min_deg: StrictFloat | None = Field(default=None, ge=KNEE_MIN_LIMIT_DEG, le=KNEE_MAX_LIMIT_DEG)
    knee_max_deg: StrictFloat | None = Field(default=None, ge=KNEE_MIN_LIMIT_DEG, le=KNEE_MAX_LIMIT_DEG)
    torque_limit_nm: StrictFloat | None = Field(default=None, gt=0.0, le=DEVICE_TORQUE_LIMIT_NM)
    is_demo: StrictBool | None = None


class PatientOut(PatientIn):
    model_config = ConfigDict(extra="ignore")

    id: int
    deleted: bool
    created_at_unix_s: float
    updated_at_unix_s: float

    @field_validator("birth_date")
    @classmethod
    def _plausible_birth(cls, value: dt.date) -> dt.date:
        return value  # stored rows were validated on the way in


_COLUMNS = tuple(PatientIn.model_fields)


def patient_out(row: dict[str, Any]) -> PatientOut:
    return PatientOut.model_validate(
        {**row, "is_demo": bool(row["is_demo"]), "deleted": bool(row["deleted"])}
    )


def _row_values(body: PatientIn) -> list[Any]:
    data = body.model_dump(mode="json")
    data["is_demo"] = int(body.is_demo)
    return [data[c] for c in _COLUMNS]


def _check_controller_limits(svc: Svc, body: PatientIn) -> None:
    """A patient whose limits the controller would refuse at session start is refused now, at the field."""
    limits = limits_from_controller(svc)
    if limits is None:
        return
    refused = []
    if body.torque_limit_nm > limits.torque_limit_max_nm:
        refused.append(
            (
                "torque_limit_nm",
                f"at most {limits.torque_limit_max_nm:g} N·m, the orthosis's configured limit",
            )
        )
    if body.knee_min_deg < limits.knee_min_deg:
        refused.append(
            ("knee_min_deg", f"at least {limits.knee_min_deg:g}°, the orthosis's configured range")
        )
    if body.knee_max_deg > limits.knee_max_deg:
        refused.append(("knee_max_deg", f"at most {limits.knee_max_deg:g}°, the orthosis's configured range"))
    if refused:
        raise HTTPException(
            status_code=422,
            detail=[{"loc": ["body", name], "type": "limit", "msg": msg} for name, msg in refused],
        )


def _check_trainee_demo(user: User, is_demo: bool) -> None:
    if user.role is Role.TRAINEE and not is_demo:
        raise HTTPException(
            status_code=403, detail="trainees may only work with demo patients (is_demo=true)"
        )


@router.get("")
def list_patients(
    user: CareUser,
    svc: Svc,
    q: str = Query(default="", max_length=100),
    include_deleted: bool = False,
) -> list[PatientOut]:
    where = ["1 = 1"]
    params: list[Any] = []
    if not include_deleted:
        where.append("deleted = 0")
    if user.role is Role.TRAINEE:
        where.append("is_demo = 1")
    rows = svc.store.query_all(
        f"SELECT * FROM patients WHERE {' AND '.join(where)} ORDER BY last_name, first_name, id",
        tuple(params),
    )
    if q:
        # In Python, not SQL LIKE: accents and letters such as ø fold as a therapist types them.
        fields = ("record_number", "first_name", "last_name", "diagnosis")
        rows = [r for r in rows if matches(q, *(r[f] for f in fields))]
    svc.audit_now(user, "patient.list", "patient", None)
    return [patient_out(r) for r in rows]


@router.post("", status_code=201)
def create_patient(body: PatientIn, user: CareUser, svc: Svc) -> PatientOut:
    _check_trainee_demo(user, body.is_demo)
    _check_controller_limits(svc, body)
    now = svc.clock()
    with svc.store.write() as db:
        if list(
            db.query("SELECT 1 FROM patients WHERE record_number = ? AND deleted = 0", [body.record_number])
        ):
            raise HTTPException(
                status_code=409, detail=f"record_number {body.record_number!r} already exists"
            )
        cursor = db.execute(
            f"INSERT INTO patients ({', '.join(_COLUMNS)}, deleted, created_by, created_at_unix_s,"
            f" updated_at_unix_s) VALUES ({', '.join('?' * len(_COLUMNS))}, 0, ?, ?, ?)",
            [*_row_values(body), user.id, now, now],
        )
        patient_id = int(cursor.lastrowid or 0)
        svc.audit(db, user, "patient.create", "patient", patient_id)
        row = next(iter(db.query("SELECT * FROM patients WHERE id = ?", [patient_id])))
    return patient_out(row)


@router.get("/{patient_id}")
def get_patient(patient_id: RowId, user: CareUser, svc: Svc) -> PatientOut:
    row = visible_patient(svc, user, patient_id, include_deleted=True)
    svc.audit_now(user, "patient.read", "patient", patient_id)
    return patient_out(row)


@router.patch("/{patient_id}")
def patch_patient(patient_id: RowId, body: PatientPatch, user: CareUser, svc: Svc) -> PatientOut:
    row = visible_patient(svc, user, patient_id)
    if body.is_demo is not None and body.is_demo != bool(row["is_demo"]):
        raise HTTPException(
            status_code=403,
            detail=f"is_demo: only an admin may change it (PUT /api/patients/{patient_id}/demo)",
        )
    merged = {c: row[c] for c in _COLUMNS} | body.model_dump(exclude_unset=True, exclude_none=True)
    merged["is_demo"] = bool(merged["is_demo"])
    try:
        checked = PatientIn.model_validate(merged)
    except ValidationError as exc:
        raise HTTPException(
            status_code=422,
            detail=[
                {"loc": ["body", *map(str, e["loc"])], "msg": e["msg"], "type": e["type"]}
                for e in exc.errors()
            ],
        ) from exc
    _check_trainee_demo(user, checked.is_demo)
    _check_controller_limits(svc, checked)
    with svc.store.write() as db:
        clash = db.query(
            "SELECT 1 FROM patients WHERE record_number = ? AND deleted = 0 AND id != ?",
            [checked.record_number, patient_id],
        )
        if list(clash):
            raise HTTPException(
                status_code=409, detail=f"record_number {checked.record_number!r} already exists"
            )
        sets = ", ".join(f"{c} = ?" for c in _COLUMNS)
        db.execute(
            f"UPDATE patients SET {sets}, updated_at_unix_s = ? WHERE id = ?",
            [*_row_values(checked), svc.clock(), patient_id],
        )
        svc.audit(db, user, "patient.change", "patient", patient_id)
        out = next(iter(db.query("SELECT * FROM patients WHERE id = ?", [patient_id])))
    return patient_out(out)


@router.delete("/{patient_id}")
def delete_patient(patient_id: RowId, user: CareUser, svc: Svc) -> PatientOut:
    visible_patient(svc, user, patient_id)
    with svc.store.write() as db:
        db.execute(
            "UPDATE patients SET deleted = 1, updated_at_unix_s = ? WHERE id = ?", [svc.clock(), patient_id]
        )
        svc.audit(db, user, "patient.delete", "patient", patient_id)
        out = next(iter(db.query("SELECT * FROM patients WHERE id = ?", [patient_id])))
    return patient_out(out)


class DemoFlagIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    is_demo: StrictBool


class DemoFlagOut(BaseModel):
    id: int
    is_demo: bool


@router.put("/{patient_id}/demo")
def set_demo_flag(patient_id: RowId, body: DemoFlagIn, user: AdminUser, svc: Svc) -> DemoFlagOut:
    """Whether trainees see this patient: an admin's decision (the admin sees no patient data)."""
    with svc.store.write() as db:
        found = list(db.query("SELECT id FROM patients WHERE id = ? AND deleted = 0", [patient_id]))
        if not found:
            raise HTTPException(status_code=404, detail=f"patient {patient_id} not found")
        db.execute(
            "UPDATE patients SET is_demo = ?, updated_at_unix_s = ? WHERE id = ?",
            [int(body.is_demo), svc.clock(), patient_id],
        )
        svc.audit(db, user, "patient.demo_flag", "patient", patient_id)
    return DemoFlagOut(id=patient_id, is_demo=body.is_demo)
