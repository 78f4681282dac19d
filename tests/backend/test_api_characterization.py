"""The characterization endpoints: START_TEST reaches the controller with the arguments given,
progress and results come back, the fixture is set on the simulator before it is confirmed, and
trainees run tests on the simulated device only."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import pytest

from backend.context import Role
from backend.device_link import LinkReply
from controller.contract.motion import VelocityStrokeMotion, motion_to_wire
from controller.device.sim_control import SimControlClient
from controller.device.sim_node import SimulatedEpos
from controller.errors import CommandRejected
from controller.link.messages import CommandKind
from controller.plant.patient import ImposedMotionPatient
from tests.backend.conftest import Env, FakeController
from tests.backend.test_api_sim import _env, sim_endpoint  # noqa: F401  (a fixture)

#: A result as the controller keeps it (controller/identify/controller_characterization.py: the
#: context of the run, the FRF payload, where it was stored).
RESULT = {
    "test": "torque_bandwidth", "finished_unix_s": 1_797_000_000.0, "torque_controller": "hinf",
    "spring": 3, "loop_rate_hz": 200.0, "stored_in": "/var/genu/characterization/t.json",
    "bandwidth_hz": 9.3, "uncertainty_hz": 0.2, "coherence_ok": True, "frequency_hz": [1.0, 2.0],
    "magnitude_db": [0.0, -0.5], "phase_deg": [-5.0, -11.0], "coherence": [0.99, 0.98],
}  # fmt: skip


class TestingController(FakeController):
    """Answers START_TEST as the runtime does: start, confirm the fixture, the newest result."""

    __test__ = False

    def __init__(self) -> None:
        super().__init__()
        self.characterization: dict[str, Any] = {
            "test": "", "state": "idle", "progress": 0.0, "message": "", "fixture": "", "results": [],
        }  # fmt: skip
        self.status["characterization"] = self.characterization
        self.results: dict[str, dict[str, Any]] = {}

    def request(
        self, kind: CommandKind, args: Mapping[str, Any] | None = None, timeout_s: float = 1.0
    ) -> LinkReply:
        if kind is not CommandKind.START_TEST:
            return super().request(kind, args, timeout_s)
        args = dict(args or {})
        self.commands.append((kind, args))
        if args.get("confirm") is True:
            if not self.characterization["fixture"]:
                return LinkReply(False, "confirm: no knee fixture is waiting for confirmation")
            self.characterization["fixture"] = ""
            return LinkReply(True, "", {"characterization": dict(self.characterization)})
        if "result" in args:
            found = self.results.get(str(args["result"]))
            if found is None:
                return LinkReply(False, f"result={args['result']}: no result of this test yet")
            return LinkReply(True, "", {"result": found})
        self.characterization |= {"test": args["test"], "state": "running", "fixture": "held"}
        return LinkReply(True, "", {"characterization": dict(self.characterization)})


@pytest.fixture
def testing_env(env: Env) -> Env:
    controller = TestingController()
    env.svc.link = controller  # the services' link is what the routes talk to
    env.controller = controller
    return env


def test_start_progress_confirm_and_result(testing_env: Env) -> None:
    env = testing_env
    controller = env.controller
    assert isinstance(controller, TestingController)
    client = env.client(Role.CLINICIAN)
    body = {"test": "torque_bandwidth", "amplitude_nm": 3.0, "sweep_s": 6.0, "repetitions": 2}
    started = client.post("/api/characterization/tests", json=body)
    assert started.status_code == 200, started.text
    assert started.json()["characterization"]["state"] == "running"
    assert controller.commands[-1] == (CommandKind.START_TEST, body)  # omitted values stay omitted

    controller.characterization["progress"] = 0.4
    status = client.get("/api/characterization/status").json()
    assert status["progress"] == 0.4 and status["fixture"] == "held"

    # On the real device the clinician clamps the knee: the confirmation goes straight through.
    controller.status["device_kind"] = "real"
    assert client.post("/api/characterization/confirm").status_code == 200
    again = client.post("/api/characterization/confirm")
    assert again.status_code == 409 and "fixture" in again.json()["detail"]

    missing = client.get("/api/characterization/results/torque_bandwidth")
    assert missing.status_code == 404 and "no result" in missing.json()["detail"]
    controller.results["torque_bandwidth"] = RESULT
    shown = client.get("/api/characterization/results/torque_bandwidth").json()
    assert {k: shown[k] for k in RESULT} == RESULT
    assert shown["bias_nm"] is None and shown["warnings"] == []  # fields of the other tests

    # A controller answering with a malformed result is the backend's 502, not a crash.
    controller.results["torque_bandwidth"] = {"test": "torque_bandwidth"}
    bad = client.get("/api/characterization/results/torque_bandwidth")
    assert bad.status_code == 502 and "malformed" in bad.json()["detail"]


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"test": "bandwidth"}, "test"),
        ({"test": "torque_bandwidth", "amplitude_nm": 40.0}, "amplitude_nm"),
        ({"test": "torque_bandwidth", "sweep_s": "NaN"}, "sweep_s"),
        ({"test": "damping", "gain": -1.0}, "gain"),
        ({"test": "torque_bandwidth", "speed": 1.0}, "speed"),
    ],
)
def test_bad_input_is_refused_naming_the_field(testing_env: Env, body: dict[str, Any], field: str) -> None:
    response = testing_env.client(Role.CLINICIAN).post("/api/characterization/tests", json=body)
    assert response.status_code == 422, response.text
    assert field in [str(p) for e in response.json()["detail"] for p in e["loc"]]


def test_trainee_on_the_real_device_and_admin_are_refused(testing_env: Env) -> None:
    testing_env.controller.status["device_kind"] = "real"
    body = {"test": "motor_impedance"}
    trainee = testing_env.client(Role.TRAINEE).post("/api/characterization/tests", json=body)
    assert trainee.status_code == 403
    assert testing_env.client(Role.ADMIN).post("/api/characterization/tests", json=body).status_code == 403
    assert testing_env.client().get("/api/characterization/status").status_code in (401, 403)
    assert (
        testing_env.client(Role.CLINICIAN).post("/api/characterization/tests", json=body).status_code == 200
    )
    testing_env.controller.status["device_kind"] = "simulated"
    assert testing_env.client(Role.TRAINEE).post("/api/characterization/tests", json=body).status_code == 200


@pytest.fixture
def sim_testing_env(tmp_path: Path, sim_endpoint: tuple[str, SimulatedEpos]) -> Iterator[Env]:  # noqa: F811
    for env in _env(tmp_path, sim_endpoint[0]):
        controller = TestingController()
        env.svc.link = controller
        env.controller = controller
        yield env


def test_the_simulated_patient_holds_the_knee_before_the_confirmation(
    sim_testing_env: Env,
    sim_endpoint: tuple[str, SimulatedEpos],  # noqa: F811
) -> None:
    _, sim = sim_endpoint
    client = sim_testing_env.client(Role.TRAINEE)
    assert client.post("/api/sim/behaviour", json={"behaviour": "walker"}).status_code == 200
    assert client.post("/api/characterization/tests", json={"test": "torque_bandwidth"}).status_code == 200
    assert client.post("/api/characterization/confirm").status_code == 200
    assert type(sim._physics.patient).__name__ == "HeldPatient"  # type: ignore[attr-defined]
    controller = sim_testing_env.controller
    assert isinstance(controller, TestingController)

    # An imposed motion: the simulated patient becomes the drive that follows the test's profile.
    motion = VelocityStrokeMotion(speeds_rad_per_s=(0.5, 1.0))
    controller.characterization |= {"fixture": "imposed_motion", "fixture_motion": motion_to_wire(motion)}
    assert client.post("/api/characterization/confirm").status_code == 200
    patient = sim._physics.patient  # type: ignore[attr-defined]
    assert isinstance(patient, ImposedMotionPatient)
    assert patient.target(motion.approach_s + 0.1, 0.0) == pytest.approx(motion.at(0.1))

    # A motion the simulator cannot impose is refused naming it; none at all is a conflict.
    controller.characterization |= {
        "fixture": "imposed_motion", "fixture_motion": {**motion_to_wire(motion), "speeds_rad_per_s": [9.0]},
    }  # fmt: skip
    refused = client.post("/api/characterization/confirm")
    assert refused.status_code == 409 and "speeds_rad_per_s" in refused.json()["detail"]
    controller.characterization |= {"fixture": "imposed_motion", "fixture_motion": None}
    refused = client.post("/api/characterization/confirm")
    assert refused.status_code == 409 and "which motion" in refused.json()["detail"]
    # The simulator checks again what reaches its control endpoint.
    client_of_sim = SimControlClient(sim_endpoint[0])
    with pytest.raises(CommandRejected, match="speeds_rad_per_s") as refused_by_sim:
        client_of_sim._call(
            {"op": "impose_motion", "motion": {"kind": "velocity_strokes", "speeds_rad_per_s": [9]}}
        )
    assert refused_by_sim.value.field == "motion"
    confirms = [args for kind, args in controller.commands if args and args.get("confirm")]
    assert len(confirms) == 2  # the held knee and the strokes; the refused motions went no further
