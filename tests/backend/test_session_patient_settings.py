"""An open therapy session moves within its own patient's settings: its resume sends the patient's
limits again, an assessment of another patient waits until it is finished, and the device screen's
Enable does not resume it behind the session's back (the stand-in controller records what it is
sent)."""

from __future__ import annotations

from backend.context import Role
from controller.link.messages import CommandKind
from tests.backend.conftest import Env


def test_a_resume_sends_the_sessions_own_patient_limits_before_the_enable(env: Env) -> None:
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client, torque_limit_nm=6.0)
    sid = env.start_session(client, patient["id"])
    assert client.post(f"/api/sessions/{sid}/pause").json()["state"] == "paused"
    env.controller.commands.clear()
    assert client.post(f"/api/sessions/{sid}/start").json()["state"] == "running"
    kinds = [kind for kind, _ in env.controller.commands]
    assert CommandKind.SET_LIMITS in kinds and kinds.index(CommandKind.SET_LIMITS) < kinds.index(
        CommandKind.ENABLE
    )
    limits = next(args for kind, args in env.controller.commands if kind is CommandKind.SET_LIMITS)
    assert limits is not None and abs(limits["torque_limit_nm"] - 6.0) < 1e-12


def test_an_assessment_of_another_patient_waits_until_the_open_session_is_finished(env: Env) -> None:
    client = env.client(Role.CLINICIAN)
    walking = env.create_patient(client, torque_limit_nm=6.0)
    other = env.create_patient(client, torque_limit_nm=12.0)
    sid = env.start_session(client, walking["id"])
    assert client.post(f"/api/sessions/{sid}/pause").json()["state"] == "paused"
    env.controller.commands.clear()
    refused = client.post(f"/api/patients/{other['id']}/assessments", json={"kind": "range_of_motion"})
    assert refused.status_code == 409, refused.text
    assert f"session {sid}" in refused.json()["detail"]
    assert env.controller.commands == []  # the other patient's limits never reached the controller


def test_the_device_screens_enable_does_not_resume_an_open_session(env: Env) -> None:
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client)
    sid = env.start_session(client, patient["id"])
    assert client.post(f"/api/sessions/{sid}/pause").json()["state"] == "paused"
    env.controller.commands.clear()
    refused = client.post("/api/device/enable")
    assert refused.status_code == 409, refused.text
    assert "resume it from its live screen" in refused.json()["detail"]
    assert CommandKind.ENABLE not in [kind for kind, _ in env.controller.commands]
    assert client.post(f"/api/sessions/{sid}/start").json()["state"] == "running"


def test_a_paused_session_resumes_within_its_patients_limits_after_the_record_was_deleted(env: Env) -> None:
    # Deleting the record hides the patient from lists; the session already under way is finished
    # as it began, with the same limits, not left paused by a 404.
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client, torque_limit_nm=6.0)
    sid = env.start_session(client, patient["id"])
    assert client.post(f"/api/sessions/{sid}/pause").json()["state"] == "paused"
    deleted = client.delete(f"/api/patients/{patient['id']}")
    assert deleted.status_code in (200, 204), deleted.text
    env.controller.commands.clear()
    resumed = client.post(f"/api/sessions/{sid}/start")
    assert resumed.status_code == 200 and resumed.json()["state"] == "running", resumed.text
    limits = next(args for kind, args in env.controller.commands if kind is CommandKind.SET_LIMITS)
    assert limits is not None and abs(limits["torque_limit_nm"] - 6.0) < 1e-12
