"""Torque-tracking sessions carry their signal to the controller's SET_MODE; bad signals are 422s."""

from __future__ import annotations

from typing import Any

import pytest

from backend.context import Role
from controller.commands import torque_signal
from controller.control.torque_signals import ChirpTorque, SineTorque, StepTorque
from controller.link.messages import CommandKind
from tests.backend.conftest import Env


def _create(env: Env, signal: Any, mode: str = "torque_tracking", torque_limit_nm: float = 8.0) -> Any:
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client, torque_limit_nm=torque_limit_nm)
    body: dict[str, Any] = {"patient_id": patient["id"], "mode": mode, "device": "simulated"}
    if signal is not None:
        body["signal"] = signal
    return client, client.post("/api/sessions", json=body)


@pytest.mark.parametrize(
    ("signal", "expected"),
    [
        ({"kind": "sine", "amplitude_nm": 6.0, "frequency_hz": 0.1}, SineTorque(6.0, 0.1)),
        (
            {"kind": "chirp", "amplitude_nm": 5.0, "peak_frequency_hz": 20.0, "sweep_s": 20.0, "repeats": 4},
            ChirpTorque(5.0, 0.0, 20.0, 20.0, 4),
        ),
        ({"kind": "step", "amplitude_nm": -3.0, "start_s": 1.0}, StepTorque(-3.0, 1.0)),
    ],
)
def test_the_signal_reaches_set_mode_as_the_controller_parses_it(
    env: Env, signal: Any, expected: Any
) -> None:
    client, created = _create(env, signal)
    assert created.status_code == 201, created.text
    assert created.json()["signal"]["kind"] == signal["kind"]
    started = client.post(f"/api/sessions/{created.json()['id']}/start")
    assert started.status_code == 200, started.text
    (args,) = [a for k, a in env.controller.commands if k is CommandKind.SET_MODE]
    assert args is not None and args["mode"] == "torque_tracking"
    assert torque_signal(args) == expected
    assert client.get(f"/api/sessions/{created.json()['id']}").json()["signal"] == created.json()["signal"]


@pytest.mark.parametrize(
    ("signal", "loc", "limit"),
    [
        ({"kind": "sine", "amplitude_nm": 16.0, "frequency_hz": 1.0}, ["amplitude_nm"], "15"),
        ({"kind": "sine", "amplitude_nm": 2.0, "frequency_hz": 80.0}, ["frequency_hz"], "50"),
        ({"kind": "chirp", "sweep_s": 0.01}, ["sweep_s"], "0.1"),
        ({"kind": "chirp", "repeats": 101}, ["repeats"], "100"),
        ({"kind": "step", "amplitude_nm": 3.0, "start_s": 601.0}, ["start_s"], "600"),
        ({"kind": "square", "amplitude_nm": 3.0}, [], "sine"),
        ({"kind": "sine", "amplitude_nm": 2.0, "frequency_hz": 1.0, "phase": 1.0}, ["phase"], "Extra"),
    ],
)
def test_bad_signals_are_refused_naming_the_field_and_the_limit(
    env: Env, signal: Any, loc: list[str], limit: str
) -> None:
    _, response = _create(env, signal)
    assert response.status_code == 422
    (error,) = response.json()["detail"]
    assert error["loc"][:2] == ["body", "signal"]
    if loc:
        assert error["loc"][-len(loc) :] == loc
    assert limit in error["msg"], error


def test_non_finite_signal_values_are_refused(env: Env) -> None:
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client)
    pid = patient["id"]
    raw = (
        f'{{"patient_id": {pid}, "mode": "torque_tracking", "device": "simulated",'
        ' "signal": {"kind": "sine", "amplitude_nm": NaN, "frequency_hz": 1.0}}'
    )
    response = client.post("/api/sessions", content=raw, headers={"content-type": "application/json"})
    assert response.status_code == 422 and "amplitude_nm" in response.json()["detail"][0]["loc"]


def test_the_signal_must_fit_the_patients_torque_limit(env: Env) -> None:
    _, response = _create(
        env, {"kind": "sine", "amplitude_nm": 6.0, "frequency_hz": 0.1}, torque_limit_nm=5.0
    )
    assert response.status_code == 422
    (error,) = response.json()["detail"]
    assert error["loc"] == ["body", "signal", "amplitude_nm"] and "5 N m" in error["msg"]


def test_torque_tracking_needs_a_signal_and_other_modes_refuse_one(env: Env) -> None:
    _, missing = _create(env, None)
    assert missing.status_code == 422 and missing.json()["detail"][0]["loc"] == ["body", "signal"]
    _, extra = _create(env, {"kind": "step", "amplitude_nm": 1.0}, mode="transparent")
    assert extra.status_code == 422 and "only for mode torque_tracking" in extra.json()["detail"][0]["msg"]
