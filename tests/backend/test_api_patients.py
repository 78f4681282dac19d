"""Patients: fields, validation with the limit named, search, soft delete, demo-only trainees."""

from __future__ import annotations

import pytest

from backend.context import Role


def test_create_read_patch_search_and_soft_delete(env) -> None:
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client, last_name="Oliveira", diagnosis="ACL reconstruction")
    assert patient["torque_limit_nm"] == 8.0 and patient["deleted"] is False
    got = client.get(f"/api/patients/{patient['id']}").json()
    assert got["record_number"] == patient["record_number"] and got["birth_date"] == "1961-04-02"
    patched = client.patch(f"/api/patients/{patient['id']}", json={"notes": "walks with a cane"})
    assert patched.status_code == 200 and patched.json()["notes"] == "walks with a cane"
    env.create_patient(client, last_name="Pereira")
    found = client.get("/api/patients", params={"q": "oliv"}).json()
    assert [p["id"] for p in found] == [patient["id"]]
    assert [p["id"] for p in client.get("/api/patients", params={"q": "ACL"}).json()] == [patient["id"]]
    assert client.get("/api/patients", params={"q": "%"}).json() == []  # wildcards are literal
    assert client.delete(f"/api/patients/{patient['id']}").json()["deleted"] is True
    assert patient["id"] not in [p["id"] for p in client.get("/api/patients").json()]
    listed = client.get("/api/patients", params={"include_deleted": True}).json()
    assert patient["id"] in [p["id"] for p in listed]
    # The record stays readable, but no longer editable.
    assert client.get(f"/api/patients/{patient['id']}").status_code == 200
    assert client.patch(f"/api/patients/{patient['id']}", json={"notes": "x"}).status_code == 404


def test_search_finds_names_however_they_are_typed(env) -> None:
    client = env.client(Role.CLINICIAN)
    orsted = env.create_patient(client, record_number="MRN-Ø1", first_name="Søren", last_name="Ørsted")
    muller = env.create_patient(client, record_number="MRN-U2", first_name="Jürgen", last_name="Müller")
    strasse = env.create_patient(client, record_number="MRN-S3", last_name="Straße")
    env.create_patient(client, record_number="MRN-O4", last_name="Oliveira")

    def found(q: str) -> list[int]:
        return [p["id"] for p in client.get("/api/patients", params={"q": q}).json()]

    assert found("orsted") == [orsted["id"]]
    assert found("ØRSTED") == [orsted["id"]]
    assert found("soren") == [orsted["id"]]
    assert found("muller") == [muller["id"]]
    assert found("jurg") == [muller["id"]]
    assert found("strasse") == [strasse["id"]]
    assert found("Straße") == [strasse["id"]]
    assert found("mrn-o1") == [orsted["id"]]


@pytest.mark.parametrize(
    ("field", "value", "limit"),
    [
        ("torque_limit_nm", 16.0, "15"),
        ("torque_limit_nm", 0.0, "0"),
        ("body_mass_kg", 400.0, "250"),
        ("height_m", 0.2, "0.5"),
        ("knee_max_deg", 130.0, "114.5"),
        ("knee_min_deg", -20.0, "-5.1"),
        ("sex", "unknown", "female"),
        ("treated_side", "both", "left"),
        ("birth_date", "2999-01-01", "today"),
    ],
)
def test_out_of_range_fields_are_422_naming_field_and_limit(env, field, value, limit) -> None:
    client = env.client(Role.CLINICIAN)
    response = client.post("/api/patients", json=env.patient_body(**{field: value}))
    assert response.status_code == 422
    errors = response.json()["detail"]
    assert any(e["loc"][-1] == field and limit in e["msg"] for e in errors), errors


def test_non_finite_numbers_are_refused(env) -> None:
    client = env.client(Role.CLINICIAN)
    body = env.patient_body()
    raw = (
        '{"record_number": "NAN-1", "first_name": "A", "last_name": "B", "birth_date": "1970-01-01",'
        ' "sex": "male", "body_mass_kg": NaN, "height_m": 1.8, "treated_side": "right",'
        ' "torque_limit_nm": Infinity}'
    )
    response = client.post("/api/patients", content=raw, headers={"Content-Type": "application/json"})
    assert response.status_code == 422
    fields = {e["loc"][-1] for e in response.json()["detail"]}
    assert {"body_mass_kg", "torque_limit_nm"} <= fields
    assert body["record_number"] != "NAN-1"


def test_range_must_be_ordered_and_patch_is_revalidated(env) -> None:
    client = env.client(Role.CLINICIAN)
    bad = client.post("/api/patients", json=env.patient_body(knee_min_deg=50, knee_max_deg=40))
    assert bad.status_code == 422 and "knee_min_deg" in str(bad.json())
    patient = env.create_patient(client)
    patched = client.patch(f"/api/patients/{patient['id']}", json={"knee_max_deg": -1.0})
    assert patched.status_code == 422 and "knee_min_deg" in str(patched.json())
    over = client.patch(f"/api/patients/{patient['id']}", json={"torque_limit_nm": 99})
    assert over.status_code == 422 and "15" in str(over.json())


def test_duplicate_record_number_is_409(env) -> None:
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client)
    again = client.post(
        "/api/patients", json={**env.patient_body(), "record_number": patient["record_number"]}
    )
    assert again.status_code == 409


def test_trainee_sees_and_creates_demo_patients_only(env) -> None:
    clinician = env.client(Role.CLINICIAN)
    trainee = env.client(Role.TRAINEE)
    real = env.create_patient(clinician)
    demo = env.create_patient(clinician, is_demo=True)
    assert [p["id"] for p in trainee.get("/api/patients").json()] == [demo["id"]]
    assert trainee.get(f"/api/patients/{real['id']}").status_code == 404
    assert trainee.patch(f"/api/patients/{real['id']}", json={"notes": "x"}).status_code == 404
    assert trainee.delete(f"/api/patients/{real['id']}").status_code == 404
    assert trainee.post("/api/patients", json=env.patient_body()).status_code == 403
    assert trainee.post("/api/patients", json=env.patient_body(is_demo=True)).status_code == 201
    assert trainee.patch(f"/api/patients/{demo['id']}", json={"is_demo": False}).status_code == 403


def test_reads_and_changes_are_audited_without_health_data(env) -> None:
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client, diagnosis="UNIQUE-DIAGNOSIS-TEXT")
    client.get(f"/api/patients/{patient['id']}")
    rows = env.svc.store.query_all("SELECT * FROM audit_log")
    actions = [(r["action"], r["target_id"]) for r in rows]
    assert ("patient.create", patient["id"]) in actions and ("patient.read", patient["id"]) in actions
    dump = str(rows)
    assert "UNIQUE-DIAGNOSIS-TEXT" not in dump and patient["last_name"] not in dump
