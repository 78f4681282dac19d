"""The assessment endpoints: ASSESS reaches the controller after the patient's limits, with the
leg's gravity from the record; the result is stored once with the patient and its date, listed,
and turned into a proposed schedule that saves through the schedules' own path.

The stand-in controller re-validates ASSESS with the controller's own parser and answers with the
real procedure's figures on the lockstep twin (controller/assess/twin.py), so what is stored and
proposed is what an assessment measures, not typed figures."""

from __future__ import annotations

from typing import Any

import pytest

from backend.context import Role
from controller.assess.twin import SPASTIC
from controller.link.messages import CommandKind
from tests.backend.conftest import AssessingController, Env


@pytest.fixture
def assess_env(env: Env) -> Env:
    controller = AssessingController()
    env.svc.link = controller
    env.controller = controller
    return env


def test_start_follow_store_list_and_propose(assess_env: Env) -> None:
    env = assess_env
    controller = env.controller
    assert isinstance(controller, AssessingController)
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client, torque_limit_nm=9.0, body_mass_kg=80.0, height_m=1.8)
    started = client.post(f"/api/patients/{patient['id']}/assessments", json={"kind": "velocity_resistance"})
    assert started.status_code == 201, started.text
    out = started.json()
    assert out["state"] == "running" and out["result"] is None
    kinds = [k for k, _ in controller.commands]
    assert kinds.index(CommandKind.SET_LIMITS) < kinds.index(CommandKind.ASSESS)
    sent = next(dict(a or {}) for k, a in controller.commands if k is CommandKind.ASSESS)
    assert sent["body_mass_kg"] == 80.0 and sent["shank_length_m"] == pytest.approx(0.246 * 1.8)
    assert controller.spec.torque_cap_nm == pytest.approx(0.8 * 9.0)  # a fifth below the patient's 9 N m

    following = client.get(f"/api/assessments/{out['id']}").json()
    assert following["state"] == "running" and following["progress"] == 0.3

    proposal = client.get(f"/api/assessments/{out['id']}/proposed-schedule")
    assert proposal.status_code == 409

    controller.finish(env)
    done = client.get(f"/api/assessments/{out['id']}").json()
    assert done["state"] == "succeeded" and done["finished_at_unix_s"] is not None
    figures = done["result"]["velocity_resistance"]
    assert figures["threshold_rad_per_s"] == pytest.approx(SPASTIC.threshold_rad_per_s, abs=0.05)
    again = client.get(f"/api/assessments/{out['id']}").json()
    assert again == done  # completed once
    listed = client.get(f"/api/patients/{patient['id']}/assessments").json()
    assert [a["id"] for a in listed] == [out["id"]]

    proposal = client.get(f"/api/assessments/{out['id']}/proposed-schedule").json()
    swing = proposal["phases"][1]
    assert "passive stiffness" in swing["stiffness"]["rule"] and "reflex gain" in swing["damping"]["rule"]
    assert swing["damping"]["value"] == pytest.approx(figures["reflex_gain_nm_s_per_rad"], abs=0.01)
    # Reviewed and edited, then saved through the schedules' path (a version, audited there).
    phases = proposal["schedule"]
    phases[0]["stiffness_nm_per_rad"] = 90.0
    saved = client.post(
        f"/api/patients/{patient['id']}/schedules", json={"name": "From assessment", "phases": phases}
    )
    assert saved.status_code == 201, saved.text
    assert saved.json()["latest"]["phases"][0]["stiffness_nm_per_rad"] == 90.0
    actions = [r["action"] for r in env.svc.store.query_all("SELECT action FROM audit_log ORDER BY id")]
    assert "assessment.start.velocity_resistance" in actions and "assessment.succeeded" in actions
    assert "schedule.create" in actions


def test_a_protocol_beyond_the_patients_limits_is_refused(assess_env: Env) -> None:
    client = assess_env.client(Role.CLINICIAN)
    patient = assess_env.create_patient(client, torque_limit_nm=5.0)
    refused = client.post(
        f"/api/patients/{patient['id']}/assessments", json={"kind": "range_of_motion", "torque_cap_nm": 8.0}
    )
    assert refused.status_code == 409 and "torque_cap_nm" in refused.json()["detail"]
    assert client.get(f"/api/patients/{patient['id']}/assessments").json() == []


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"kind": "tardieu"}, "kind"),
        ({"kind": "range_of_motion", "slow_speed_deg_per_s": 90.0}, "slow_speed_deg_per_s"),
        ({"kind": "range_of_motion", "torque_cap_nm": "NaN"}, "torque_cap_nm"),
        ({"kind": "velocity_resistance", "speeds_deg_per_s": [30.0, 90.0]}, "speeds_deg_per_s"),
        ({"kind": "range_of_motion", "body_mass_kg": 70.0}, "body_mass_kg"),
    ],
)
def test_bad_input_is_refused_naming_the_field(assess_env: Env, body: dict[str, Any], field: str) -> None:
    client = assess_env.client(Role.CLINICIAN)
    patient = assess_env.create_patient(client)
    response = client.post(f"/api/patients/{patient['id']}/assessments", json=body)
    assert response.status_code == 422, response.text
    assert field in [str(p) for e in response.json()["detail"] for p in e["loc"]]


def test_trainee_on_the_real_device_and_admin_are_refused(assess_env: Env) -> None:
    clinician = assess_env.client(Role.CLINICIAN)
    patient = assess_env.create_patient(clinician)
    assess_env.controller.status["device_kind"] = "real"
    body = {"kind": "range_of_motion"}
    url = f"/api/patients/{patient['id']}/assessments"
    assert assess_env.client(Role.ADMIN).post(url, json=body).status_code == 403
    trainee = assess_env.client(Role.TRAINEE).post(url, json=body)
    assert trainee.status_code in (403, 404)
