"""The patient's progress across sessions (GET /api/patients/{id}/progress) on a real SQLite file
with recorded sessions: the assessments' figures by date, each session's range of motion and gait
cycles, and the support each phase needed at a session's end, read from the recording of the
session where assist-as-needed adapted it and from the schedule for the one where it did not."""

from __future__ import annotations

import math

import pytest

from backend.context import Role
from backend.end_support import end_stiffness
from controller.assess.twin import SPASTIC
from tests.backend.conftest import (
    ADAPT_RAMP_S,
    DAY_S,
    GAIT_CYCLE_S,
    PHASES,
    SESSION_SAMPLES,
    STANCE_SHARE,
    Env,
    ProgressRecord,
    assisted_support,
)


def test_progress_across_sessions_and_assessments(progress_record: ProgressRecord) -> None:
    env, patient = progress_record.env, progress_record.patient
    client = env.client(Role.CLINICIAN)
    progress = client.get(f"/api/patients/{patient['id']}/progress")
    assert progress.status_code == 200, progress.text
    body = progress.json()

    fixed, assisted = body["sessions"]
    assert (fixed["session_id"], assisted["session_id"]) == (
        progress_record.fixed_session,
        progress_record.assisted_session,
    )
    assert assisted["started_at_unix_s"] - fixed["started_at_unix_s"] >= DAY_S
    assert (fixed["assist_as_needed"], assisted["assist_as_needed"]) == (False, True)
    metrics = client.get(f"/api/sessions/{assisted['session_id']}/metrics").json()
    for key in ("knee_rom_deg", "knee_min_deg", "knee_max_deg", "gait_cycles", "duration_s"):
        assert assisted[key] == metrics[key], key
    assert 30 < fixed["knee_rom_deg"] < 35 and fixed["gait_cycles"] == 2  # 0.6 rad, 5 s of 2.2 s cycles

    # The fixed session: the schedule's own stiffness.
    assert [p["stiffness_nm_per_rad"] for p in fixed["support"]] == [100.0, 25.0]
    # The adaptive one: what each phase settled on in the last gait cycle the recording holds.
    last_t = (sum(SESSION_SAMPLES) - 1) / env.controller.rate_hz
    cycle, progress_at_end = divmod(last_t / GAIT_CYCLE_S, 1.0)
    assert (progress_at_end - STANCE_SHARE) * GAIT_CYCLE_S > ADAPT_RAMP_S  # it ended settled in swing
    expected = [assisted_support(int(cycle), True), assisted_support(int(cycle), False)]
    support = assisted["support"]
    assert [p["stiffness_nm_per_rad"] for p in support] == pytest.approx(expected)
    assert expected != [100.0, 25.0]  # the check can tell adapted from scheduled support
    assert [p["schedule_nm_per_rad"] for p in support] == [100.0, 25.0]
    assert [(p["start_percent"], p["end_percent"]) for p in support] == [(0.0, 60.0), (60.0, 100.0)]

    first, second = body["assessments"]
    assert [first["assessment_id"], second["assessment_id"]] == list(progress_record.assessment_ids)
    assert first["finished_at_unix_s"] < fixed["started_at_unix_s"] < assisted["started_at_unix_s"]
    assert assisted["started_at_unix_s"] < second["finished_at_unix_s"]
    stored = client.get(f"/api/assessments/{first['assessment_id']}").json()["result"]
    rom, velocity = stored["range_of_motion"], stored["velocity_resistance"]
    assert first["flexion_limit_deg"] == pytest.approx(math.degrees(rom["flexion_limit_rad"]))
    assert first["extension_limit_deg"] == pytest.approx(math.degrees(rom["extension_limit_rad"]))
    assert first["passive_stiffness_nm_per_rad"] == pytest.approx(
        sum(s["stiffness_nm_per_rad"] for s in stored["passive_stiffness"]["segments"]) / 3
    )
    assert first["catch_speed_deg_per_s"] == pytest.approx(math.degrees(SPASTIC.threshold_rad_per_s), abs=3.0)
    assert first["catch_angle_deg"] == pytest.approx(math.degrees(velocity["catch_angle_rad"]))
    assert first["resistance_growth_nm_s_per_rad"] == velocity["resistance_growth_nm_s_per_rad"]
    assert first["tardieu_x"] == velocity["scale"]["tardieu_x"]
    # Range of motion alone: no stiffness or catch to show.
    assert second["kind"] == "range_of_motion" and second["flexion_limit_deg"] is not None
    assert second["passive_stiffness_nm_per_rad"] is None and second["catch_angle_deg"] is None

    actions = [r["action"] for r in env.svc.store.query_all("SELECT action FROM audit_log")]
    assert "patient.progress.read" in actions


def test_a_session_ended_within_a_ramp_keeps_the_phase_before(env: Env) -> None:
    """A phase entered less than its transition time before the end has not reached its new value:
    its support is the previous pass's."""
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client)
    version = client.post(
        f"/api/patients/{patient['id']}/schedules", json={"name": "gait", "phases": env.phases()}
    ).json()["latest"]["id"]
    sid = client.post(
        "/api/sessions",
        json={"patient_id": patient["id"], "schedule_version_id": version, "mode": "variable_impedance",
              "device": "simulated"},
    ).json()["id"]  # fmt: skip
    client.post(f"/api/sessions/{sid}/start")
    env.controller.adapted = assisted_support
    # Two cycles and 0.02 s into the third: the third stance is still ramping from the swing's.
    env.controller.produce(round((2 * GAIT_CYCLE_S + 0.02) * env.controller.rate_hz) + 1)
    env.pump()
    client.post(f"/api/sessions/{sid}/stop")
    row = env.svc.store.query_one("SELECT first_seq, last_seq FROM sessions WHERE id = ?", (sid,))
    assert row is not None
    conn = env.svc.store.reader()
    try:
        ends = end_stiffness(conn, sid, row["first_seq"], row["last_seq"], PHASES)
    finally:
        conn.close()
    assert ends == pytest.approx([assisted_support(1, True), assisted_support(1, False)])
    assert assisted_support(2, True) != assisted_support(1, True)


def test_a_trainee_sees_simulated_sessions_only(env: Env) -> None:
    client = env.client(Role.TRAINEE)
    patient = env.create_patient(env.client(Role.CLINICIAN), is_demo=True)
    with env.svc.store.write() as db:
        db.execute(
            "INSERT INTO sessions (patient_id, mode, torque_controller, device_kind, device_serial, state,"
            " created_by, created_at_unix_s, started_at_unix_s, stopped_at_unix_s)"
            " VALUES (?, 'transparent', 'hinf', 'real', 'EPOS-1', 'stopped', 1, 1.0, 1.0, 2.0)",
            [patient["id"]],
        )
    assert client.get(f"/api/patients/{patient['id']}/progress").json()["sessions"] == []
    seen = env.client(Role.CLINICIAN).get(f"/api/patients/{patient['id']}/progress").json()
    assert len(seen["sessions"]) == 1 and seen["sessions"][0]["support"] == []
