"""GET /api/device/status: everything the controller's STATUS says, and the device kind the console knows."""

from __future__ import annotations

import pytest

from backend.context import Role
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
    assert status["device_kind"] is None  # the controller does not say, nobody connected yet


def test_device_kind_comes_from_the_connect_call(env: Env) -> None:
    env.controller.status = dict(RUNTIME_STATUS)
    client = env.client(Role.CLINICIAN)
    assert client.post("/api/device/connect", json={"device": "simulated"}).status_code == 200
    assert client.get("/api/device/status").json()["device_kind"] == "simulated"


def test_device_kind_comes_from_the_open_session(env: Env) -> None:
    env.controller.status = dict(RUNTIME_STATUS)
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client)
    created = client.post(
        "/api/sessions",
        json={
            "patient_id": patient["id"],
            "mode": "transparent",
            "device": "real",
            "device_serial": "EPOS-7",
        },
    )
    assert client.post(f"/api/sessions/{created.json()['id']}/start").status_code == 200
    assert client.get("/api/device/status").json()["device_kind"] == "real"
    # ... and a trainee may not drive it.
    assert env.client(Role.TRAINEE).post("/api/device/enable").status_code == 403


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
