"""The trainee's simulator controls through a real `genu sim` control endpoint (in-process SimulatedEpos)."""

from __future__ import annotations

import socket
import threading
import uuid
from collections.abc import Iterator
from pathlib import Path

import can
import pytest
import zmq

from backend.app import create_app
from backend.context import Role, Services
from controller.device.sim_node import SimulatedEpos
from controller.device.sim_process import _serve_control, control_socket, default_physics
from controller.settings import SimulatorSettings
from tests.backend.conftest import Env, FakeClock, FakeController, settings_for


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def sim_endpoint() -> Iterator[tuple[str, SimulatedEpos]]:
    """The simulator's control endpoint code (`_serve_control`) on loopback, with a real SimulatedEpos."""
    settings = SimulatorSettings()
    sim = SimulatedEpos(
        can.Bus(interface="virtual", channel=f"genu-backend-sim-{uuid.uuid4().hex}"),
        default_physics(settings),
        node_id=settings.node_id,
    )
    endpoint = f"tcp://127.0.0.1:{_free_port()}"
    context = zmq.Context()
    sock, auth = control_socket(context, endpoint)
    stop = threading.Event()
    thread = threading.Thread(target=_serve_control, args=(sim, sock, stop), daemon=True)
    thread.start()
    try:
        yield endpoint, sim
    finally:
        stop.set()
        thread.join(timeout=2.0)
        sock.close()
        auth.stop()
        context.term()
        sim.close()


def _env(tmp_path: Path, endpoint: str, timeout_s: float = 2.0) -> Iterator[Env]:
    clock = FakeClock()
    controller = FakeController()
    app = create_app(
        settings_for(tmp_path, sim_control_endpoint=endpoint, controller_timeout_s=timeout_s),
        controller,
        clock=clock,
        pump=False,
    )
    svc: Services = app.state.services
    e = Env(app, svc, controller, clock, tmp_path)
    for role in Role:
        e.add_account(role.value, role)
    yield e
    svc.store.close()


@pytest.fixture
def sim_env(tmp_path: Path, sim_endpoint: tuple[str, SimulatedEpos]) -> Iterator[Env]:
    yield from _env(tmp_path, sim_endpoint[0])


def test_behaviour_reaches_the_simulated_patient(
    sim_env: Env, sim_endpoint: tuple[str, SimulatedEpos]
) -> None:
    _, sim = sim_endpoint
    client = sim_env.client(Role.TRAINEE)
    names = client.get("/api/sim/behaviours").json()
    assert "walker" in names and "spastic" in names
    physics = sim._physics
    assert type(physics.patient).__name__ == "HeldPatient"  # type: ignore[attr-defined]
    response = client.post("/api/sim/behaviour", json={"behaviour": "spastic"})
    assert response.status_code == 200, response.text
    assert type(physics.patient).__name__ == "SpasticPatient"  # type: ignore[attr-defined]


def test_faults_are_injected_and_cleared_in_the_simulator(sim_env: Env) -> None:
    client = sim_env.client(Role.CLINICIAN)
    assert "drop_frames" in client.get("/api/sim/faults").json()
    on = client.post("/api/sim/faults", json={"fault": "drop_frames", "active": True, "value": 0.5})
    assert on.status_code == 200, on.text
    assert on.json()["faults_injected"] == ["drop_frames"]
    assert client.get("/api/sim/status").json()["faults_injected"] == ["drop_frames"]
    off = client.post("/api/sim/faults", json={"fault": "drop_frames", "active": False})
    assert off.json()["faults_injected"] == []


def test_a_value_the_simulator_refuses_is_a_422_naming_the_field(sim_env: Env) -> None:
    client = sim_env.client(Role.CLINICIAN)
    response = client.post("/api/sim/faults", json={"fault": "drop_frames", "active": True, "value": 2.0})
    assert response.status_code == 422
    (error,) = response.json()["detail"]
    assert error["loc"] == ["body", "value"] and "[0, 1]" in error["msg"]
    unknown = client.post("/api/sim/faults", json={"fault": "gremlins", "active": True})
    assert unknown.status_code == 422 and unknown.json()["detail"][0]["loc"] == ["body", "fault"]
    params = client.post("/api/sim/behaviour", json={"behaviour": "walker", "params": {"speed": 1.0}})
    assert params.status_code == 422 and params.json()["detail"][0]["loc"] == ["body", "params"]


def test_trainees_may_not_drive_the_simulator_of_a_real_device(sim_env: Env) -> None:
    sim_env.controller.status["device_kind"] = "real"
    response = sim_env.client(Role.TRAINEE).post("/api/sim/behaviour", json={"behaviour": "walker"})
    assert response.status_code == 403
    assert (
        sim_env.client(Role.CLINICIAN).post("/api/sim/behaviour", json={"behaviour": "walker"}).status_code
        == 200
    )
    assert (
        sim_env.client(Role.ADMIN).post("/api/sim/behaviour", json={"behaviour": "walker"}).status_code == 403
    )


def test_without_a_simulator_the_answer_is_409(env: Env) -> None:
    response = env.client(Role.CLINICIAN).post("/api/sim/behaviour", json={"behaviour": "walker"})
    assert response.status_code == 409
    assert "GENU_SIM_CONTROL_ENDPOINT" in response.json()["detail"]


def test_a_silent_simulator_is_a_503(tmp_path: Path) -> None:
    for e in _env(tmp_path, f"tcp://127.0.0.1:{_free_port()}", timeout_s=0.2):
        response = e.client(Role.CLINICIAN).post(
            "/api/sim/faults", json={"fault": "bus_silence", "active": True}
        )
        assert response.status_code == 503 and "did not answer" in response.json()["detail"]


def test_the_endpoint_setting_refuses_a_remote_address(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="sim_control_endpoint"):
        settings_for(tmp_path, sim_control_endpoint="tcp://10.0.0.5:5570")


def test_a_trainee_needs_no_connect_and_is_told_to_wait_while_no_device_is_reported(sim_env: Env) -> None:
    trainee = sim_env.client(Role.TRAINEE)
    # No POST /api/device/connect: the simulated orthosis the controller reports is enough.
    assert trainee.post("/api/sim/behaviour", json={"behaviour": "walker"}).status_code == 200
    sim_env.controller.status["device_kind"] = None
    waiting = trainee.post("/api/sim/behaviour", json={"behaviour": "walker"})
    assert waiting.status_code == 503
    assert "not connected yet" in waiting.json()["detail"] and "Simulated" in waiting.json()["detail"]
    sim_env.controller.status["device_kind"] = "real"
    real = trainee.post("/api/sim/behaviour", json={"behaviour": "walker"})
    assert real.status_code == 403 and "simulated orthosis only" in real.json()["detail"]
