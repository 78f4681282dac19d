"""Audit log API (admin): recent records and a chain check."""

from __future__ import annotations

from fastapi import APIRouter, Query
from pydantic import BaseModel

from backend.audit_chain import verify_chain
from backend.context import AdminUser, Svc

router = APIRouter(prefix="/api/audit", tags=["audit"])


class AuditVerifyOut(BaseModel):
    records: int
    ok: bool
    first_bad_id: int | None
    problem: str
    #: Newest records not yet in the anchor outside the database (0 unless a crash came between).
    unanchored: int


class AuditRecordOut(BaseModel):
    """One audit record: ids and actions only, never health data (migrations/0001_initial.sql)."""

    id: int
    at_unix_s: float
    account_id: int | None
    action: str
    target_type: str
    target_id: int | None
    prev_sha256: str
    sha256: str


@router.get("/verify")
def verify(user: AdminUser, svc: Svc) -> AuditVerifyOut:
    with svc.store.read() as db:
        verdict = verify_chain(db, svc.anchor)
    return AuditVerifyOut(
        records=verdict.records,
        ok=verdict.ok,
        first_bad_id=verdict.first_bad_id,
        problem=verdict.problem,
        unanchored=verdict.unanchored,
    )


@router.get("")
def recent(user: AdminUser, svc: Svc, limit: int = Query(default=200, ge=1, le=1000)) -> list[AuditRecordOut]:
    rows = svc.store.query_all("SELECT * FROM audit_log ORDER BY id DESC LIMIT ?", (limit,))
    return [AuditRecordOut.model_validate(r) for r in rows]
