"""Live controls of a running session: the schedule's stiffness scaled by a percentage, a switch to
transparent or hold and back; each reaches the controller in a form its own parsers take
(controller/control/schedule.py, controller/commands.py) and is recorded as a session event."""

from __future__ import annotations

from typing import Any

from backend.context import Role
from controller import commands
from controller.control.schedule import StiffnessSchedule
from controller.link.messages import CommandKind
from controller.modes import ControlMode
from tests.backend.conftest import Env


def _running(env: Env, mode: str = "variable_impedance") -> tuple[Any, int, list[dict[str, Any]]]:
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client)
    phases = env.phases()
    schedule = client.post(f"/api/patients/{patient['id']}/schedules", json={"name": "s", "phases": phases})
    body = {"patient_id": patient["id"], "mode": mode, "device": "simulated"}
    if mode != "transparent":
        body["schedule_version_id"] = schedule.json()["latest"]["id"]
    sid = client.post("/api/sessions", json=body).json()["id"]
    assert client.post(f"/api/sessions/{sid}/start").status_code == 200
    env.controller.commands.clear()
    return client, sid, phases


def _sent(env: Env, kind: CommandKind) -> list[dict[str, Any]]:
    return [a or {} for k, a in env.controller.commands if k is kind]


def test_scaling_the_stiffness_loads_the_scaled_schedule_and_records_it(env: Env) -> None:
    client, sid, phases = _running(env)
    assert client.post(f"/api/sessions/{sid}/stiffness-scale", json={"percent": 50}).status_code == 200
    (args,) = _sent(env, CommandKind.LOAD_SCHEDULE)
    loaded = StiffnessSchedule.from_dict(args["schedule"])  # the controller's own parser
    sent_k = [p["stiffness_nm_per_rad"] for p in args["schedule"]["phases"]]
    assert sent_k == [0.5 * p["stiffness_nm_per_rad"] for p in phases]
    assert len(loaded.phases) == len(phases)
    events = client.get(f"/api/sessions/{sid}/events").json()
    assert events[-1]["kind"] == "schedule_change" and events[-1]["detail"]["stiffness_scale_percent"] == 50

    too_much = client.post(f"/api/sessions/{sid}/stiffness-scale", json={"percent": 400})
    assert too_much.status_code == 422 and too_much.json()["detail"][0]["loc"] == ["body", "percent"]
    assert len(_sent(env, CommandKind.LOAD_SCHEDULE)) == 1  # nothing sent for the refused one


def test_switching_to_transparent_or_hold_and_back_to_the_schedule(env: Env) -> None:
    client, sid, _ = _running(env)
    for mode in ("transparent", "position_hold", "session"):
        assert client.post(f"/api/sessions/{sid}/live-mode", json={"mode": mode}).status_code == 200
    sent = _sent(env, CommandKind.SET_MODE)
    parsed = [commands.enum_value(a, "mode", ControlMode) for a in sent]
    assert parsed == [ControlMode.TRANSPARENT, ControlMode.POSITION_HOLD, ControlMode.VARIABLE_IMPEDANCE]
    assert sent[-1]["gait_timing"] == "trajectory"  # the session's own pace again
    events = client.get(f"/api/sessions/{sid}/events").json()
    # Each switch is recorded as a mode change, beside the controller command it sent.
    assert sum(e["kind"] == "command" for e in events) >= 3
    kinds = [(e["kind"], e["detail"].get("mode")) for e in events if e["kind"] == "mode_change"]
    assert kinds[-3:] == [
        ("mode_change", "transparent"),
        ("mode_change", "position_hold"),
        ("mode_change", "variable_impedance"),
    ]
    assert client.post(f"/api/sessions/{sid}/live-mode", json={"mode": "torque_tracking"}).status_code == 422


def test_no_live_control_outside_a_live_session_or_its_mode(env: Env) -> None:
    client, sid, _ = _running(env, mode="transparent")
    refused = client.post(f"/api/sessions/{sid}/stiffness-scale", json={"percent": 80})
    assert refused.status_code == 422 and "variable-impedance" in refused.json()["detail"][0]["msg"]
    assert client.post(f"/api/sessions/{sid}/stop").status_code == 200
    ended = client.post(f"/api/sessions/{sid}/live-mode", json={"mode": "transparent"})
    assert ended.status_code == 409


def test_the_open_session_is_found_again(env: Env) -> None:
    client, sid, _ = _running(env)
    assert [s["id"] for s in client.get("/api/sessions-open").json()] == [sid]
    assert client.post(f"/api/sessions/{sid}/stop").status_code == 200
    assert client.get("/api/sessions-open").json() == []
