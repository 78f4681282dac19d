"""A variable-impedance session's gait timing: stored with the session (migration 0006), shown in
SessionOut, carried to the controller's SET_MODE as it parses it; refused for other modes."""

from __future__ import annotations

import sqlite3
from typing import Any

import pytest

from backend.context import Role
from backend.db import connect, migrate, migration_files
from controller import commands
from controller.control.chain import GaitTiming
from controller.link.messages import CommandKind
from tests.backend.conftest import Env
from tests.backend.test_db_migrations import MIGRATIONS


def _create(env: Env, mode: str, **extra: Any) -> Any:
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client)
    schedule = client.post(
        f"/api/patients/{patient['id']}/schedules", json={"name": "s", "phases": env.phases()}
    ).json()
    body: dict[str, Any] = {
        "patient_id": patient["id"],
        "schedule_version_id": schedule["latest"]["id"],
        "mode": mode,
        "device": "simulated",
        **extra,
    }
    return client, client.post("/api/sessions", json=body)


@pytest.mark.parametrize(("given", "expected"), [({}, "trajectory"), ({"gait_timing": "online"}, "online")])
def test_the_gait_timing_is_stored_and_reaches_set_mode(
    env: Env, given: dict[str, str], expected: str
) -> None:
    client, created = _create(env, "variable_impedance", **given)
    assert created.status_code == 201, created.text
    assert created.json()["gait_timing"] == expected
    sid = created.json()["id"]
    assert client.post(f"/api/sessions/{sid}/start").status_code == 200
    (args,) = [a for k, a in env.controller.commands if k is CommandKind.SET_MODE]
    assert args is not None and args["mode"] == "variable_impedance"
    parsed = commands.optional_enum_value(args, "gait_timing", GaitTiming, GaitTiming.TRAJECTORY)
    assert parsed is GaitTiming(expected) and args["gait_timing"] == expected
    assert client.get(f"/api/sessions/{sid}").json()["gait_timing"] == expected
    listed = client.get(f"/api/patients/{created.json()['patient_id']}/sessions").json()
    assert [s["gait_timing"] for s in listed] == [expected]


def test_unknown_timings_and_online_for_other_modes_are_refused_at_the_field(env: Env) -> None:
    _, bad = _create(env, "variable_impedance", gait_timing="patient")
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "gait_timing"]
    _, other = _create(env, "fixed_impedance", gait_timing="online")
    assert other.status_code == 422
    (error,) = other.json()["detail"]
    assert error["loc"] == ["body", "gait_timing"] and "only for mode variable_impedance" in error["msg"]


def test_sessions_before_version_6_followed_the_reference(tmp_path: Any) -> None:
    db = connect(tmp_path / "v5.sqlite")
    assert migrate(db, MIGRATIONS, up_to=5) == 5
    db.execute(
        "INSERT INTO accounts (username, display_name, role, password_hash, created_at_unix_s)"
        " VALUES ('c', 'C', 'clinician', 'x', 0)"
    )
    db.execute(
        "INSERT INTO patients (record_number, first_name, last_name, birth_date, sex, body_mass_kg,"
        " height_m, treated_side, knee_min_deg, knee_max_deg, torque_limit_nm, created_by,"
        " created_at_unix_s, updated_at_unix_s) VALUES ('R1', 'A', 'B', '1970-01-01', 'male', 70, 1.7,"
        " 'left', 0, 60, 5, 1, 0, 0)"
    )
    db.execute(
        "INSERT INTO sessions (patient_id, mode, torque_controller, device_kind, device_serial, state,"
        " created_by, created_at_unix_s) VALUES (1, 'variable_impedance', 'hinf', 'simulated', '',"
        " 'stopped', 1, 0)"
    )
    assert migrate(db, MIGRATIONS) == len(migration_files(MIGRATIONS))
    assert db.execute("SELECT gait_timing FROM sessions").fetchone()[0] == "trajectory"
    with pytest.raises(sqlite3.IntegrityError, match="CHECK"):
        db.execute("UPDATE sessions SET gait_timing = 'patient'")
    db.close()
