"""GET /api/device/status: everything the controller's STATUS says, the device kind it reports, and the
rules that follow from it (a session starts only on the device the controller drives; trainees only on
the simulated one, never during another user's session); every command in the record and the audit log."""

from __future__ import annotations

import json

import pytest

from backend.audit_chain import verify_chain
from backend.context import Role
from backend.controller_session import audit_arguments
from controller.link.messages import CommandKind
from tests.backend.conftest import Env

RUNTIME_STATUS = {  # the shape of controller/runtime.py `status()`
    "drive_state": "operation_enabled",
    "safety_state": "ready",
    "enabled": False,
    "mode": "transparent",
    "torque_controller": "hinf",
    "fault": "following_error",
    "fault_reason": "following error 0.4 rad",
    "calibrated": True,
    "loop_rate_hz": 1000.0,
    "seq": 42,
    "torque_limit_nm": 7.5,
}


def test_status_reports_every_field_of_the_controller(env: Env) -> None:
    env.controller.status = dict(RUNTIME_STATUS)
    status = env.client(Role.CLINICIAN).get("/api/device/status").json()
    for key in ("drive_state", "safety_state", "fault", "fault_reason", "calibrated", "loop_rate_hz"):
        assert status[key] == RUNTIME_STATUS[key], key
    assert status["torque_limit_nm"] == 7.5
    assert status["connected"] is True and status["controller_alive"] is True
    assert status["device_kind"] is None  # the controller does not say


def test_a_fault_of_the_drive_alone_is_the_status_fault_with_its_reset(env: Env) -> None:
    # The supervisor has latched nothing, the drive is in fault (its own): the controller refuses to
    # move until it is reset, so the screens need it as the fault they show with a Reset.
    env.controller.status = dict(RUNTIME_STATUS, fault="", fault_reason="", drive_state="fault")
    status = env.client(Role.CLINICIAN).get("/api/device/status").json()
    assert status["fault"] == "drive_emcy" and "did not see (drive state fault)" in status["fault_reason"]
    # Its fault reaction still running, a reset would not be taken: nothing to reset yet.
    env.controller.status["drive_state"] = "fault_reaction_active"
    assert env.client(Role.CLINICIAN).get("/api/device/status").json()["fault"] == ""
    # The supervisor's own fault is reported as it is, and a lost controller before the drive's.
    env.controller.status = dict(RUNTIME_STATUS, drive_state="fault")
    assert env.client(Role.CLINICIAN).get("/api/device/status").json()["fault"] == "following_error"
    env.controller.status = dict(RUNTIME_STATUS, fault="", fault_reason="", drive_state="fault")
    env.svc.extras["controller_lost"] = "the controller stopped answering"
    assert env.client(Role.CLINICIAN).get("/api/device/status").json()["fault"] == "controller_lost"


def test_the_device_kind_is_what_the_controller_reports_never_what_a_client_says(env: Env) -> None:
    env.controller.status = dict(RUNTIME_STATUS)  # a controller that does not say: nothing claimed
    clinician, trainee = env.client(Role.CLINICIAN), env.client(Role.TRAINEE)
    refused = clinician.post("/api/device/connect", json={"device": "simulated"})
    assert refused.status_code == 409 and "unidentified" in refused.text
    assert clinician.get("/api/device/status").json()["device_kind"] is None
    env.controller.status["device_kind"] = "real"
    # A trainee's connect on a fresh backend claims nothing: the clinician still connects the real one.
    assert trainee.post("/api/device/connect", json={"device": "simulated"}).status_code == 409
    assert clinician.post("/api/device/connect", json={"device": "real"}).status_code == 200
    assert clinician.get("/api/device/status").json()["device_kind"] == "real"
    assert clinician.post("/api/device/connect", json={"device": "simulated"}).status_code == 409


def _session(env: Env, client: object, patient: dict[str, object], device: str) -> int:
    body = {"patient_id": patient["id"], "mode": "transparent", "device": device}
    if device == "real":
        body["device_serial"] = "EPOS-7"
    created = client.post("/api/sessions", json=body)  # type: ignore[attr-defined]
    assert created.status_code == 201, created.text
    return int(created.json()["id"])


def test_a_session_starts_only_on_the_device_the_controller_reports(env: Env) -> None:
    env.controller.status = dict(RUNTIME_STATUS) | {"device_kind": "simulated"}
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client)
    sid = _session(env, client, patient, "real")
    refused = client.post(f"/api/sessions/{sid}/start")
    assert refused.status_code == 409 and "the controller drives the simulated one" in refused.text
    assert CommandKind.ENABLE not in env.controller.kinds()
    env.controller.status["device_kind"] = "real"
    assert client.post(f"/api/sessions/{sid}/start").status_code == 200
    assert client.get("/api/device/status").json()["device_kind"] == "real"
    # ... and a trainee may not drive it.
    assert env.client(Role.TRAINEE).post("/api/device/enable").status_code == 403


def test_a_trainee_never_enables_a_real_drive_whatever_the_request_says(env: Env) -> None:
    env.controller.status = dict(RUNTIME_STATUS) | {"device_kind": "real"}
    trainee = env.client(Role.TRAINEE)
    demo = env.create_patient(trainee, is_demo=True)
    sid = _session(env, trainee, demo, "simulated")  # the label is the client's; the device is not
    refused = trainee.post(f"/api/sessions/{sid}/start")
    assert refused.status_code == 403 and "controller drives the real one" in refused.text
    for path in ("/api/device/enable", "/api/device/reset-fault", "/api/device/calibrate"):
        body = {"procedure": "backlash"} if path.endswith("calibrate") else None
        assert trainee.post(path, json=body).status_code == 403, path
    assert not {CommandKind.ENABLE, CommandKind.OPEN_SESSION} & set(env.controller.kinds())


def test_a_trainee_cannot_take_the_device_from_a_clinician(env: Env) -> None:
    env.controller.status = dict(RUNTIME_STATUS) | {"device_kind": "simulated"}
    clinician, trainee = env.client(Role.CLINICIAN), env.client(Role.TRAINEE)
    demo = env.create_patient(clinician, is_demo=True)
    running = _session(env, clinician, demo, "simulated")
    assert clinician.post(f"/api/sessions/{running}/start").status_code == 200
    mine = _session(env, trainee, demo, "simulated")
    assert trainee.post(f"/api/sessions/{mine}/start").status_code == 409
    for path in ("/api/device/enable", "/api/device/reset-fault", "/api/device/disable"):
        assert trainee.post(path).status_code == 403, path
    assert trainee.post("/api/device/estop").status_code == 200  # the stop works for everyone


def test_every_command_of_a_session_is_in_its_record_and_the_audit_log(env: Env) -> None:
    env.controller.status = dict(RUNTIME_STATUS) | {"device_kind": "simulated"}
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client)
    sid = _session(env, client, patient, "simulated")
    env.controller.refuse[CommandKind.ENABLE] = "the drive is in fault: reset the fault first"
    assert client.post(f"/api/sessions/{sid}/start").status_code == 409
    del env.controller.refuse[CommandKind.ENABLE]
    assert client.post(f"/api/sessions/{sid}/start").status_code == 200
    assert client.post(f"/api/sessions/{sid}/stop").status_code == 200
    events = [e["detail"] for e in client.get(f"/api/sessions/{sid}/events").json() if e["kind"] == "command"]
    sent = [(e["command"], e["ok"]) for e in events]
    assert sent[:5] == [
        ("open_session", True), ("set_limits", True), ("set_torque_controller", True), ("set_mode", True),
        ("enable", False),
    ]  # fmt: skip
    assert events[4]["reason"] == "the drive is in fault: reset the fault first"
    limits = events[1]["args"]
    assert limits["torque_limit_nm"] == patient["torque_limit_nm"] and "knee_max_rad" in limits
    assert sent[-3:] == [("stop", True), ("disable", True), ("close_session", True)]
    actions = [
        r["action"]
        for r in env.svc.store.query_all(
            "SELECT action FROM audit_log WHERE target_type = 'session' AND target_id = ?", (sid,)
        )
    ]
    assert "controller.set_limits.accepted" in actions and "controller.enable.refused" in actions
    assert "controller.close_session.accepted" in actions
    # The audit log holds the arguments too (numbers and enumerations), and the refusal's reason.
    audited = {
        r["action"]: json.loads(r["detail_json"])
        for r in env.svc.store.query_all(
            "SELECT action, detail_json FROM audit_log WHERE target_type = 'session' AND target_id = ?"
            " AND action LIKE 'controller.%'",
            (sid,),
        )
    }
    assert audited["controller.set_limits.accepted"]["args"]["torque_limit_nm"] == patient["torque_limit_nm"]
    assert audited["controller.set_mode.accepted"]["args"]["mode"] == "transparent"
    assert audited["controller.enable.refused"]["reason"] == "the drive is in fault: reset the fault first"
    with env.svc.store.read() as db:
        assert verify_chain(db).ok


def test_the_audit_log_keeps_numbers_and_enumerations_of_arguments_never_free_text_or_secrets() -> None:
    args = {
        "reason": "Mrs Example's knee hurt", "mode": "fixed_impedance", "stiffness_nm_per_rad": 15.0,
        "signal": {"kind": "sine", "amplitude_nm": 6.0, "label": "free text"}, "session": "session-4",
        "account": "clin", "api_key": 12345, "password": "hunter2", "csrf_token": "x", "nan": float("nan"),
        "enabled": True, "phases": [0.1, 0.2],
    }  # fmt: skip
    assert audit_arguments(args) == {
        "mode": "fixed_impedance", "stiffness_nm_per_rad": 15.0,
        "signal": {"kind": "sine", "amplitude_nm": 6.0}, "session": "session-4", "account": "clin",
        "enabled": True, "phases": [0.1, 0.2],
    }  # fmt: skip


def test_without_a_controller_nothing_is_claimed(env: Env) -> None:
    env.controller.refuse[CommandKind.STATUS] = "timeout"
    status = env.client(Role.CLINICIAN).get("/api/device/status").json()
    assert status["connected"] is False and status["fault_reason"] == "timeout"
    assert status["torque_limit_nm"] is None and status["safety_state"] == ""


def test_status_carries_the_controllers_design_check(env: Env) -> None:
    from controller.control.torque import make_torque_controller
    from controller.modes import TorqueControllerKind
    from controller.safety.design_gate import DesignGate, LoopModel

    verdict = DesignGate(LoopModel.for_spring(3)).prime(
        make_torque_controller(TorqueControllerKind.HINF, 1 / 200.0, spring_number=3)
    )
    env.controller.status = dict(RUNTIME_STATUS) | {"design_check": verdict.as_status()}
    shown = env.client(Role.CLINICIAN).get("/api/device/status").json()["design_check"]
    assert shown["state"] == "passed" and shown["controller"] == "hinf"
    assert shown["gain_margin_db"] == pytest.approx(verdict.check.gain_margin_db)
    assert shown["gain_margin_db"] >= shown["min_gain_margin_db"]
