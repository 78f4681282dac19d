"""Bad input is refused with a 4xx naming the field, and nothing is stored: numbers are not coerced
from strings or booleans, names hold no control characters, the phase count is checked first, and
only an admin changes whether a patient is a demo patient (shown to trainees)."""

from __future__ import annotations

import pytest

from backend.context import Role
from backend.schedules import MAX_PHASES


def _fields(response) -> list[str]:  # type: ignore[no-untyped-def]
    return [".".join(map(str, e["loc"][1:])) for e in response.json()["detail"]]


def _count(env, table: str) -> int:  # type: ignore[no-untyped-def]
    return len(env.svc.store.query_all(f"SELECT 1 FROM {table}"))


def test_a_number_sent_as_a_string_or_a_boolean_is_refused(env) -> None:
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client)
    phases = env.phases()
    phases[0]["stiffness_nm_per_rad"] = "10"
    response = client.post(f"/api/patients/{patient['id']}/schedules", json={"name": "s", "phases": phases})
    assert response.status_code == 422 and _fields(response) == ["phases.0.stiffness_nm_per_rad"]
    assert _count(env, "schedules") == 0
    for field, value in (("body_mass_kg", "70"), ("torque_limit_nm", True), ("is_demo", 1)):
        response = client.post("/api/patients", json=env.patient_body(**{field: value}))
        assert response.status_code == 422 and _fields(response) == [field], (field, response.text)
    assert _count(env, "patients") == 1
    fault = client.post("/api/sim/faults", json={"fault": "drop_frames", "active": True, "value": False})
    assert fault.status_code == 422 and _fields(fault) == ["value"]


def test_every_write_path_refuses_a_number_sent_as_a_string_and_keeps_what_was_stored(env) -> None:
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client)
    schedule = client.post(
        f"/api/patients/{patient['id']}/schedules", json={"name": "s", "phases": env.phases()}
    ).json()
    phases = env.phases()
    phases[1]["damping_nm_s_per_rad"] = "0.5"
    version = client.post(f"/api/schedules/{schedule['id']}/versions", json={"phases": phases})
    assert version.status_code == 422 and _fields(version) == ["phases.1.damping_nm_s_per_rad"]
    assert _count(env, "schedule_versions") == 1
    changed = client.patch(f"/api/patients/{patient['id']}", json={"body_mass_kg": "80", "first_name": "Bia"})
    assert changed.status_code == 422 and _fields(changed) == ["body_mass_kg"]
    stored = client.get(f"/api/patients/{patient['id']}").json()
    assert stored["body_mass_kg"] == patient["body_mass_kg"] and stored["first_name"] == patient["first_name"]
    renamed = client.patch(f"/api/patients/{patient['id']}", json={"last_name": "Souza\x00"})
    assert renamed.status_code == 422 and _fields(renamed) == ["last_name"]
    assert client.get(f"/api/patients/{patient['id']}").json()["last_name"] == patient["last_name"]


@pytest.mark.parametrize("bad", ["Ana\x00", "Ana\x1b[31m", "Ana\nSouza", "\x7f"])
def test_names_with_control_characters_are_refused(env, bad: str) -> None:
    client = env.client(Role.CLINICIAN)
    response = client.post("/api/patients", json=env.patient_body(first_name=bad))
    assert response.status_code == 422 and _fields(response) == ["first_name"]
    assert _count(env, "patients") == 0
    ok = client.post("/api/patients", json=env.patient_body(notes="line one\nline two\tindented"))
    assert ok.status_code == 201  # free text keeps its line breaks and tabs
    assert client.post("/api/patients", json=env.patient_body(notes="a\x00b")).status_code == 422


def test_the_phase_count_is_checked_before_any_phase_is(env) -> None:
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client)
    bad_phase = {**env.phases()[0], "stiffness_nm_per_rad": "not a number"}
    response = client.post(
        f"/api/patients/{patient['id']}/schedules", json={"name": "s", "phases": [bad_phase] * 1000}
    )
    # One error, the count: none of the 1000 phases was validated.
    assert response.status_code == 422 and _fields(response) == ["phases"]
    assert f"at most {MAX_PHASES} phases" in response.json()["detail"][0]["msg"]
    huge = client.post(
        f"/api/patients/{patient['id']}/schedules", json={"name": "s", "phases": [bad_phase] * 100_000}
    )
    assert huge.status_code == 413  # the body limit refuses it before it is parsed
    assert _count(env, "schedules") == 0


def test_only_an_admin_changes_is_demo(env) -> None:
    clinician = env.client(Role.CLINICIAN)
    trainee = env.client(Role.TRAINEE)
    admin = env.client(Role.ADMIN)
    patient = env.create_patient(clinician, is_demo=False)
    refused = clinician.patch(f"/api/patients/{patient['id']}", json={"is_demo": True})
    assert refused.status_code == 403 and "is_demo" in refused.json()["detail"]
    assert trainee.get(f"/api/patients/{patient['id']}").status_code == 404
    unchanged = clinician.patch(f"/api/patients/{patient['id']}", json={"is_demo": False, "notes": "n"})
    assert unchanged.status_code == 200  # sending the current value is no change
    assert clinician.put(f"/api/patients/{patient['id']}/demo", json={"is_demo": True}).status_code == 403
    assert admin.put(f"/api/patients/{patient['id']}/demo", json={"is_demo": True}).status_code == 200
    assert trainee.get(f"/api/patients/{patient['id']}").status_code == 200
    actions = [r["action"] for r in env.svc.store.query_all("SELECT action FROM audit_log")]
    assert "patient.demo_flag" in actions


def test_patch_with_an_explicit_null_leaves_the_field_as_it_is(env) -> None:
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client)
    response = client.patch(f"/api/patients/{patient['id']}", json={"notes": None, "first_name": "Bia"})
    assert response.status_code == 200
    assert response.json()["notes"] == patient["notes"] and response.json()["first_name"] == "Bia"
