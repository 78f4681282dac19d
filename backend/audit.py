"""Audit log API (admin): recent records and a chain check."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Query

from backend.audit_chain import verify_chain
from backend.context import AdminUser, Svc

router = APIRouter(prefix="/api/audit", tags=["audit"])


@router.get("/verify")
def verify(user: AdminUser, svc: Svc) -> dict[str, Any]:
    with svc.store.read() as db:
        verdict = verify_chain(db)
    return {
        "records": verdict.records,
        "ok": verdict.ok,
        "first_bad_id": verdict.first_bad_id,
        "problem": verdict.problem,
    }


@router.get("")
def recent(user: AdminUser, svc: Svc, limit: int = Query(default=200, ge=1, le=1000)) -> list[dict[str, Any]]:
    return svc.store.query_all("SELECT * FROM audit_log ORDER BY id DESC LIMIT ?", (limit,))
