"""A patient's progress across sessions, read from the database: each finished session's range of
motion, gait cycles and the support each schedule phase needed at its end, and each succeeded
assessment's figures (range of motion, passive stiffness, resistance to fast stretch).

The support at a session's end is what the orthosis gave: for a session where assist-as-needed ran,
the stiffness each phase settled on, from the recording (backend/end_support.py); for a session on a
fixed schedule, the schedule's own stiffness. The patient page (GET /api/patients/{id}/progress)
and the PDF report (backend/export/pdf_export.py) both read it here.
"""

from __future__ import annotations

import json
import math
import sqlite3
from typing import Any

from pydantic import BaseModel

from backend.end_support import end_stiffness
from backend.metrics import compute_metrics
from controller.contract.enums import AssessmentKind, AssistAction, ControlMode, DeviceKind
from controller.contract.messages import CommandKind


class PhaseSupport(BaseModel):
    start_percent: float
    end_percent: float
    #: What the phase got at the end of the session, N m/rad (None: the recording never reached it).
    stiffness_nm_per_rad: float | None
    #: The schedule's stiffness for the phase, N m/rad: where assist-as-needed started from.
    schedule_nm_per_rad: float


class SessionProgress(BaseModel):
    session_id: int
    started_at_unix_s: float | None
    mode: ControlMode
    #: Assist-as-needed ran in this session (its support is then read from the recording).
    assist_as_needed: bool
    duration_s: float
    gait_cycles: int
    knee_min_deg: float | None
    knee_max_deg: float | None
    knee_rom_deg: float
    mean_stiffness_nm_per_rad: float | None
    rms_torque_error_nm: float | None
    #: One entry per phase of the session's schedule; empty for a session without one.
    support: list[PhaseSupport]


class AssessmentProgress(BaseModel):
    assessment_id: int
    kind: AssessmentKind
    finished_at_unix_s: float
    extension_limit_deg: float | None
    flexion_limit_deg: float | None
    #: Mean over the parts of the range (N m/rad).
    passive_stiffness_nm_per_rad: float | None
    #: At the fastest stretch; None without a catch or when velocity resistance was not assessed.
    catch_angle_deg: float | None
    #: The stretch speed above which the resistance catches (velocity threshold), deg/s.
    catch_speed_deg_per_s: float | None
    #: Growth of the resistance with the stretch speed, N m per rad/s.
    resistance_growth_nm_s_per_rad: float | None
    tardieu_x: int | None
    modified_ashworth_analogue: str | None


class ProgressOut(BaseModel):
    patient_id: int
    #: Finished sessions, oldest first.
    sessions: list[SessionProgress]
    #: Succeeded assessments, oldest first.
    assessments: list[AssessmentProgress]


def _rows(conn: sqlite3.Connection, sql: str, params: tuple[Any, ...]) -> list[dict[str, Any]]:
    cursor = conn.execute(sql, params)
    names = [d[0] for d in cursor.description]
    return [dict(zip(names, row, strict=True)) for row in cursor.fetchall()]


def _degrees(value: Any) -> float | None:
    return None if value is None else math.degrees(float(value))


def _metrics(conn: sqlite3.Connection, session_id: int) -> dict[str, Any]:
    found = conn.execute(
        "SELECT metrics_json FROM session_metrics WHERE session_id = ?", (session_id,)
    ).fetchone()
    if found is not None:
        stored: dict[str, Any] = json.loads(found[0])
        return stored
    return compute_metrics(conn, session_id)


def _assisted(conn: sqlite3.Connection, patient_id: int) -> set[int]:
    """Sessions in which the controller accepted an assist-as-needed start (the command's record)."""
    rows = conn.execute(
        "SELECT DISTINCT e.session_id FROM session_events e JOIN sessions s ON s.id = e.session_id"
        " WHERE s.patient_id = ? AND e.kind = 'command' AND json_extract(e.detail_json, '$.command') = ?"
        " AND json_extract(e.detail_json, '$.args.action') = ? AND json_extract(e.detail_json, '$.ok') = 1",
        (patient_id, CommandKind.ASSIST.value, AssistAction.START.value),
    ).fetchall()
    return {int(r[0]) for r in rows}


def _support(conn: sqlite3.Connection, row: dict[str, Any], assisted: bool) -> list[PhaseSupport]:
    if not row["phases_json"]:
        return []
    phases: list[dict[str, Any]] = json.loads(row["phases_json"])
    if assisted:
        ends = end_stiffness(conn, row["id"], row["first_seq"], row["last_seq"], phases)
    else:
        ends = [float(p["stiffness_nm_per_rad"]) for p in phases]
    return [
        PhaseSupport(
            start_percent=p["start_percent"],
            end_percent=p["end_percent"],
            stiffness_nm_per_rad=end,
            schedule_nm_per_rad=p["stiffness_nm_per_rad"],
        )
        for p, end in zip(phases, ends, strict=True)
    ]


def _assessment(row: dict[str, Any]) -> AssessmentProgress:
    result: dict[str, Any] = json.loads(row["result_json"])
    rom = result.get("range_of_motion") or {}
    segments = (result.get("passive_stiffness") or {}).get("segments") or []
    velocity = result.get("velocity_resistance") or {}
    scale = velocity.get("scale") or {}
    passive = sum(float(s["stiffness_nm_per_rad"]) for s in segments) / len(segments) if segments else None
    growth = velocity.get("resistance_growth_nm_s_per_rad")
    return AssessmentProgress(
        assessment_id=row["id"],
        kind=AssessmentKind(row["kind"]),
        finished_at_unix_s=row["finished_at_unix_s"],
        extension_limit_deg=_degrees(rom.get("extension_limit_rad")),
        flexion_limit_deg=_degrees(rom.get("flexion_limit_rad")),
        passive_stiffness_nm_per_rad=passive,
        catch_angle_deg=_degrees(velocity.get("catch_angle_rad")),
        catch_speed_deg_per_s=_degrees(velocity.get("threshold_rad_per_s")),
        resistance_growth_nm_s_per_rad=None if growth is None else float(growth),
        tardieu_x=scale.get("tardieu_x"),
        modified_ashworth_analogue=scale.get("modified_ashworth_analogue"),
    )


def patient_progress(
    conn: sqlite3.Connection,
    patient_id: int,
    *,
    simulated_only: bool = False,
    until_unix_s: float | None = None,
) -> ProgressOut:
    """The patient's finished sessions and succeeded assessments, oldest first; with `until_unix_s`,
    only sessions started and assessments finished by then (a report's own session and before);
    with `simulated_only`, sessions on the simulated orthosis only (what a trainee may see)."""
    until = math.inf if until_unix_s is None else until_unix_s
    rows = _rows(
        conn,
        "SELECT s.id, s.started_at_unix_s, s.mode, s.device_kind, s.first_seq, s.last_seq, v.phases_json"
        " FROM sessions s LEFT JOIN schedule_versions v ON v.id = s.schedule_version_id"
        " WHERE s.patient_id = ? AND s.state IN ('stopped', 'aborted')"
        " AND COALESCE(s.started_at_unix_s, s.created_at_unix_s) <= ?"
        " ORDER BY s.started_at_unix_s, s.id",
        (patient_id, until),
    )
    if simulated_only:
        rows = [r for r in rows if r["device_kind"] == DeviceKind.SIMULATED.value]
    assisted = _assisted(conn, patient_id)
    sessions = []
    for r in rows:
        m = _metrics(conn, r["id"])
        sessions.append(
            SessionProgress(
                session_id=r["id"],
                started_at_unix_s=r["started_at_unix_s"],
                mode=ControlMode(r["mode"]),
                assist_as_needed=r["id"] in assisted,
                duration_s=m["duration_s"],
                gait_cycles=m["gait_cycles"],
                knee_min_deg=m["knee_min_deg"],
                knee_max_deg=m["knee_max_deg"],
                knee_rom_deg=m["knee_rom_deg"],
                mean_stiffness_nm_per_rad=m["mean_stiffness_nm_per_rad"],
                rms_torque_error_nm=m["rms_torque_error_nm"],
                support=_support(conn, r, r["id"] in assisted),
            )
        )
    assessments = _rows(
        conn,
        "SELECT id, kind, result_json, finished_at_unix_s FROM assessments WHERE patient_id = ?"
        " AND state = 'succeeded' AND result_json IS NOT NULL AND finished_at_unix_s <= ?"
        " ORDER BY finished_at_unix_s, id",
        (patient_id, until),
    )
    return ProgressOut(
        patient_id=patient_id, sessions=sessions, assessments=[_assessment(a) for a in assessments]
    )
