"""Stiffness schedules: versions, templates, and validation that names the field and the limit."""

from __future__ import annotations

import pytest

from backend.context import Role


def test_create_version_and_read_back(env) -> None:
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client)
    created = client.post(
        f"/api/patients/{patient['id']}/schedules", json={"name": "gait", "phases": env.phases()}
    )
    assert created.status_code == 201, created.text
    schedule = created.json()
    assert (
        schedule["latest"]["version"] == 1 and schedule["latest"]["phases"][0]["stiffness_nm_per_rad"] == 100
    )
    phases = env.phases()
    phases[1]["stiffness_nm_per_rad"] = 30
    v2 = client.post(f"/api/schedules/{schedule['id']}/versions", json={"phases": phases})
    assert v2.status_code == 201 and v2.json()["version"] == 2
    full = client.get(f"/api/schedules/{schedule['id']}").json()
    assert [v["version"] for v in full["versions"]] == [1, 2]
    assert full["latest"]["phases"][1]["stiffness_nm_per_rad"] == 30
    # Version 1 is unchanged: sessions that used it still see what they ran.
    v1 = client.get(f"/api/schedule-versions/{schedule['latest']['id']}").json()
    assert v1["phases"][1]["stiffness_nm_per_rad"] == 25
    listed = client.get(f"/api/patients/{patient['id']}/schedules").json()
    assert [s["id"] for s in listed] == [schedule["id"]]


def test_templates_include_the_papers_schedule(env) -> None:
    client = env.client(Role.TRAINEE)
    templates = {t["key"]: t for t in client.get("/api/schedule-templates").json()}
    paper = templates["cep2015_variable"]["phases"]
    assert [p["stiffness_nm_per_rad"] for p in paper] == [100, 25]
    assert all(p["damping_nm_s_per_rad"] == 0 for p in paper)
    # Every template passes the same validation as a clinician's schedule.
    patient = env.create_patient(env.client(Role.CLINICIAN), is_demo=True)
    for template in templates.values():
        body = {"name": template["name"], "phases": template["phases"]}
        assert client.post(f"/api/patients/{patient['id']}/schedules", json=body).status_code == 201


def _post(env, client, patient_id, phases):
    return client.post(f"/api/patients/{patient_id}/schedules", json={"name": "s", "phases": phases})


@pytest.mark.parametrize(
    ("index", "field", "value", "fragment"),
    [
        (0, "stiffness_nm_per_rad", 151, "150"),
        (0, "stiffness_nm_per_rad", -1, "0"),
        (1, "damping_nm_s_per_rad", 15.5, "15"),
        (1, "transition_s", 2.0, "1"),
        (0, "equilibrium_angle_deg", 200.0, "114.5"),
    ],
)
def test_phase_limits_are_422_with_field_and_limit(env, index, field, value, fragment) -> None:
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client)
    phases = env.phases()
    phases[index][field] = value
    response = _post(env, client, patient["id"], phases)
    assert response.status_code == 422
    errors = response.json()["detail"]
    assert any(
        e["loc"][-1] == field and str(index) in map(str, e["loc"]) and fragment in e["msg"] for e in errors
    ), errors


def test_non_finite_stiffness_is_refused(env) -> None:
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client)
    raw = (
        '{"name": "s", "phases": [{"start_percent": 0, "end_percent": 100, "stiffness_nm_per_rad": NaN,'
        ' "damping_nm_s_per_rad": 0}]}'
    )
    response = client.post(
        f"/api/patients/{patient['id']}/schedules", content=raw, headers={"Content-Type": "application/json"}
    )
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"][-1] == "stiffness_nm_per_rad"


@pytest.mark.parametrize(
    ("edit", "fragment"),
    [
        (lambda p: p[1].update(start_percent=55), "overlaps phases[0]"),
        (lambda p: p[1].update(start_percent=65), "leaves a gap after phases[0]"),
        (lambda p: p[0].update(start_percent=5), "phases[0].start_percent must be 0"),
        (lambda p: p[1].update(end_percent=90), "phases[1].end_percent must be 100"),
        (lambda p: p[0].update(end_percent=0), "must be greater than start_percent"),
        (lambda p: p[0].update(reference="equilibrium"), "equilibrium_angle_deg is required"),
    ],
)
def test_phase_layout_errors_are_explained(env, edit, fragment) -> None:
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client)
    phases = env.phases()
    edit(phases)
    response = _post(env, client, patient["id"], phases)
    assert response.status_code == 422
    assert fragment in str(response.json()["detail"]), response.json()


def test_new_version_is_validated_too(env) -> None:
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client)
    schedule = _post(env, client, patient["id"], env.phases()).json()
    phases = env.phases()
    phases[0]["stiffness_nm_per_rad"] = 1e9
    assert (
        client.post(f"/api/schedules/{schedule['id']}/versions", json={"phases": phases}).status_code == 422
    )
    assert client.post(f"/api/schedules/{schedule['id']}/versions", json={"phases": []}).status_code == 422


def test_other_patients_schedules_are_hidden_from_trainees(env) -> None:
    clinician = env.client(Role.CLINICIAN)
    trainee = env.client(Role.TRAINEE)
    real = env.create_patient(clinician)
    schedule = _post(env, clinician, real["id"], env.phases()).json()
    assert trainee.get(f"/api/schedules/{schedule['id']}").status_code == 404
    assert trainee.get(f"/api/schedule-versions/{schedule['latest']['id']}").status_code == 404
    assert trainee.get(f"/api/patients/{real['id']}/schedules").status_code == 404
    assert (
        trainee.post(f"/api/schedules/{schedule['id']}/versions", json={"phases": env.phases()}).status_code
        == 404
    )


def test_every_accepted_schedule_is_accepted_by_the_controllers_parser(env) -> None:
    """Contract with controller/control/schedule.py: what the backend accepts, the controller loads."""
    from backend.schedules import TEMPLATES, Phase, controller_schedule
    from controller.control.schedule import StiffnessSchedule

    edge = [
        Phase(
            start_percent=0,
            end_percent=12.5,
            stiffness_nm_per_rad=150,
            damping_nm_s_per_rad=15,
            reference="equilibrium",
            equilibrium_angle_deg=-5.1,
            transition_s=0.02,
        ),
        Phase(
            start_percent=12.5,
            end_percent=100,
            stiffness_nm_per_rad=0,
            damping_nm_s_per_rad=0,
            reference="equilibrium",
            equilibrium_angle_deg=114.5,
            transition_s=1.0,
        ),
    ]
    for phases in [t.phases for t in TEMPLATES] + [edge]:
        loaded = StiffnessSchedule.from_dict(controller_schedule(phases))
        assert [p.stiffness_nm_per_rad for p in loaded.phases] == [p.stiffness_nm_per_rad for p in phases]


def test_equilibrium_angle_only_with_equilibrium_reference(env) -> None:
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client)
    phases = env.phases()
    phases[0]["equilibrium_angle_deg"] = 10.0
    response = _post(env, client, patient["id"], phases)
    assert response.status_code == 422 and "must be null" in response.text
    phases[0]["reference"] = "equilibrium"
    assert _post(env, client, patient["id"], phases).status_code == 201
    phases[1]["transition_s"] = 0.0
    too_fast = _post(env, client, patient["id"], phases)
    assert too_fast.status_code == 422 and "0.02" in too_fast.text
