"""GET /api/patients/{id}/progress: the patient's progress across sessions and assessments
(backend/progress_store.py)."""

from __future__ import annotations

from fastapi import APIRouter

from backend.context import CareUser, Role, RowId, Svc, visible_patient
from backend.progress_store import ProgressOut, patient_progress

router = APIRouter(tags=["patients"])


@router.get("/api/patients/{patient_id}/progress")
def get_progress(patient_id: RowId, user: CareUser, svc: Svc) -> ProgressOut:
    """Per finished session: range of motion, gait cycles and the support each phase needed at its
    end; per succeeded assessment: its figures. Oldest first; a trainee sees simulated sessions only."""
    visible_patient(svc, user, patient_id, include_deleted=True)
    conn = svc.store.reader()
    try:
        out = patient_progress(conn, patient_id, simulated_only=user.role is Role.TRAINEE)
    finally:
        conn.close()
    svc.audit_now(user, "patient.progress.read", "patient", patient_id)
    return out
