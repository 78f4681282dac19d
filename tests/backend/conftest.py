"""Fixtures of the backend tests.

`FakeController` stands in for the controller process, which cannot run inside these tests: it
produces real `TelemetrySample` objects, keeps them in a ring buffer as the controller does, answers
REPLAY from it, and records every command it receives.
"""

from __future__ import annotations

import copy
import itertools
import math
import threading
from collections import OrderedDict
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import pytest
from argon2 import PasswordHasher
from fastapi import FastAPI
from fastapi.testclient import TestClient

from backend.accounts import create_account
from backend.app import create_app
from backend.context import CSRF_HEADER, Role, Services
from backend.device_link import LinkReply
from backend.settings import BackendSettings
from controller.assess.protocol import AssessmentLimits, parse_request
from controller.assess.twin import SPASTIC, assess_twin
from controller.errors import CommandRejected
from controller.link.messages import CommandKind, TelemetrySample

GAIT_CYCLE_S = 2.2  # CEP 2015 sec. 5.2
#: The stand-in's stance is the first 60 % of its gait cycle (the two-phase schedule, PHASES).
STANCE_SHARE = 0.6
#: Time over which an adapted phase's stiffness ramps from the one before (the phases' transition_s).
ADAPT_RAMP_S = 0.05

#: Assist-as-needed's support as the stand-in renders it: (gait cycle number, stance?) -> N m/rad.
AdaptedStiffness = Callable[[int, bool], float]


class FakeController:
    def __init__(self, rate_hz: float = 200.0, ring_size: int = 100_000) -> None:
        self.rate_hz = rate_hz
        self.ring_size = ring_size
        self.next_seq = 0
        self.ring: OrderedDict[int, TelemetrySample] = OrderedDict()
        self.outbox: list[TelemetrySample] = []
        self.commands: list[tuple[CommandKind, dict[str, Any] | None]] = []
        self.estops: list[str] = []
        self.refuse: dict[CommandKind, str] = {}
        self.replay_enabled = True
        self.status: dict[str, Any] = {
            "device_kind": "simulated",
            "drive_state": "operation_enabled",
            "enabled": False,
            "calibrated": True,
            "loop_rate_hz": rate_hz,
            # As the runtime reports it before any characterization test (STATUS characterization).
            "characterization": {
                "test": "", "state": "idle", "progress": 0.0, "message": "", "fixture": "",
                "fixture_motion": None, "results": [],
            },
        }  # fmt: skip
        self.fault = ""
        #: When set, each gait cycle's stance and swing stiffness (assist-as-needed adapting them),
        #: ramped over ADAPT_RAMP_S from the phase before as the schedule follower does.
        self.adapted: AdaptedStiffness | None = None
        self._lock = threading.Lock()

    def _adapted_stiffness(self, t: float, progress: float) -> float:
        assert self.adapted is not None
        cycle = int(t // GAIT_CYCLE_S)
        stance = progress < STANCE_SHARE
        target = self.adapted(cycle, stance)
        before = self.adapted(cycle - 1, False) if stance else self.adapted(cycle, True)
        into_phase_s = (progress if stance else progress - STANCE_SHARE) * GAIT_CYCLE_S
        return before + (target - before) * min(1.0, into_phase_s / ADAPT_RAMP_S)

    def make_sample(self, seq: int) -> TelemetrySample:
        t = seq / self.rate_hz
        progress = (t / GAIT_CYCLE_S) % 1.0
        angle = 0.6 * (1.0 - math.cos(2 * math.pi * progress)) / 2.0
        velocity = 0.6 * math.pi / GAIT_CYCLE_S * math.sin(2 * math.pi * progress)
        stance = progress < STANCE_SHARE
        k = 100.0 if stance else 25.0
        if self.adapted is not None:
            k = self._adapted_stiffness(t, progress)
        desired = k * (0.3 - angle)
        return TelemetrySample(
            seq=seq,
            t_s=t,
            unix_time_s=1_800_000_000.0 + t,
            drive_state="operation_enabled",
            mode="variable_impedance",
            torque_controller="hinf",
            gait_phase="mid_stance" if stance else "mid_swing",
            gait_progress=progress,
            knee_angle_rad=angle,
            knee_velocity_rad_per_s=velocity,
            reference_angle_rad=0.3,
            reference_velocity_rad_per_s=0.0,
            stiffness_nm_per_rad=k,
            damping_nm_s_per_rad=0.0,
            desired_torque_nm=desired,
            measured_torque_nm=desired - 0.1 * math.sin(7 * t),
            deflection_rad=desired / 105.0,
            motor_velocity_command_rpm=1000.0 * math.sin(t),
            motor_velocity_rpm=990.0 * math.sin(t),
            current_a=0.5,
            period_us=1e6 / self.rate_hz + (seq % 3),
            compute_us=120.0,
            overrun=seq % 500 == 499,
            limit_flags=0,
            fault=self.fault,
        )

    def produce(self, count: int, drop: Iterable[int] = ()) -> list[TelemetrySample]:
        """Run `count` ticks; samples whose seq is in `drop` are lost on the stream (kept in the ring)."""
        lost = set(drop)
        made = []
        with self._lock:
            for _ in range(count):
                sample = self.make_sample(self.next_seq)
                self.next_seq += 1
                self.ring[sample.seq] = sample
                while len(self.ring) > self.ring_size:
                    self.ring.popitem(last=False)
                if sample.seq not in lost:
                    self.outbox.append(sample)
                made.append(sample)
        return made

    # DeviceLink
    def request(
        self, kind: CommandKind, args: Mapping[str, Any] | None = None, timeout_s: float = 1.0
    ) -> LinkReply:
        with self._lock:
            self.commands.append((kind, dict(args) if args else None))
            if kind in self.refuse:
                return LinkReply(False, self.refuse[kind])
            if kind is CommandKind.REPLAY:
                if not self.replay_enabled or args is None:
                    return LinkReply(False, "ring buffer unavailable")
                rows = [
                    self.ring[s].to_row()
                    for s in range(args["from_seq"], args["to_seq"] + 1)
                    if s in self.ring
                ]
                return LinkReply(True, "", {"samples": rows})
            if kind is CommandKind.STATUS:
                return LinkReply(True, "", dict(self.status))
            if kind is CommandKind.START_TEST:
                # As the runtime answers: no result before a test has run; a start reports the state.
                if args and "result" in args:
                    return LinkReply(False, f"result={args['result']}: no result of this test yet")
                return LinkReply(True, "", {"characterization": dict(self.status["characterization"])})
            if kind is CommandKind.OPEN_SESSION:  # as the runtime: accepted with its STATUS
                return LinkReply(True, "", dict(self.status))
            if kind is CommandKind.ENABLE:
                self.status["enabled"] = True
            if kind in (CommandKind.DISABLE, CommandKind.STOP):
                self.status["enabled"] = False
            return LinkReply(True, "", {})

    def estop(self, reason: str) -> LinkReply:
        with self._lock:
            self.estops.append(reason)
            self.status["enabled"] = False
        return LinkReply(True, "", {})

    def receive(self, timeout_s: float) -> list[TelemetrySample]:
        with self._lock:
            out, self.outbox = self.outbox, []
        return out

    def close(self) -> None:
        pass

    def kinds(self) -> list[CommandKind]:
        return [k for k, _ in self.commands]


PASSWORD = "correct horse battery"
_ports = itertools.count(1)


class FakeClock:
    def __init__(self, start: float = 1_800_000_000.0) -> None:
        self.now = start

    def __call__(self) -> float:
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += seconds


@dataclass
class Env:
    app: FastAPI
    svc: Services
    controller: FakeController
    clock: FakeClock
    tmp_path: Path
    password: str = PASSWORD

    def client(self, role: Role | None = None) -> TestClient:
        client = TestClient(self.app)
        if role is not None:
            login(client, role.value)
        return client

    def add_account(self, username: str, role: Role, password: str = PASSWORD) -> int:
        with self.svc.store.write() as db:
            return create_account(
                db,
                username=username,
                display_name=username.title(),
                role=role,
                password=password,
                now=self.clock(),
            )

    def login(self, client: TestClient, username: str, password: str = PASSWORD) -> dict[str, Any]:
        return login(client, username, password)

    def patient_body(self, **changes: Any) -> dict[str, Any]:
        return patient_body(**changes)

    def phases(self) -> list[dict[str, Any]]:
        return copy.deepcopy(PHASES)

    def create_patient(self, client: TestClient, **changes: Any) -> dict[str, Any]:
        response = client.post("/api/patients", json=patient_body(**changes))
        assert response.status_code == 201, response.text
        body: dict[str, Any] = response.json()
        return body

    def start_session(
        self,
        client: TestClient,
        patient_id: int,
        *,
        phases: list[dict[str, Any]] | None = None,
        mode: str = "variable_impedance",
    ) -> int:
        """A schedule of `phases` (the default's if None) for the patient, and a session started on it."""
        version = client.post(
            f"/api/patients/{patient_id}/schedules", json={"name": "gait", "phases": phases or self.phases()}
        )
        assert version.status_code == 201, version.text
        created = client.post(
            "/api/sessions",
            json={
                "patient_id": patient_id,
                "schedule_version_id": version.json()["latest"]["id"],
                "mode": mode,
                "device": "simulated",
            },
        )
        assert created.status_code == 201, created.text
        sid = int(created.json()["id"])
        started = client.post(f"/api/sessions/{sid}/start")
        assert started.status_code == 200, started.text
        return sid

    def pump(self) -> None:
        assert self.svc.hub is not None
        self.svc.hub.pump_once()
        assert self.svc.recorder is not None
        self.svc.recorder.flush()


def login(client: TestClient, username: str, password: str = PASSWORD) -> dict[str, Any]:
    response = client.post("/api/auth/login", json={"username": username, "password": password})
    assert response.status_code == 200, response.text
    body: dict[str, Any] = response.json()
    client.headers[CSRF_HEADER] = body["csrf_token"]
    return body


def settings_for(tmp_path: Path, **extra: Any) -> BackendSettings:
    return BackendSettings(db_path=tmp_path / "genu.sqlite", frontend_dist=tmp_path / "no-dist", **extra)


PATIENT: dict[str, Any] = {
    "record_number": "MRN-0001",
    "first_name": "Ana",
    "last_name": "Souza",
    "birth_date": "1961-04-02",
    "sex": "female",
    "body_mass_kg": 68.0,
    "height_m": 1.64,
    "treated_side": "left",
    "diagnosis": "post-stroke hemiparesis",
    "notes": "prefers morning sessions",
    "knee_min_deg": 0.0,
    "knee_max_deg": 65.0,
    "torque_limit_nm": 8.0,
    "is_demo": False,
}


def patient_body(**changes: Any) -> dict[str, Any]:
    return {**PATIENT, "record_number": f"MRN-{next(_ports):04d}", **changes}


PHASES = [
    {
        "start_percent": 0,
        "end_percent": 60,
        "stiffness_nm_per_rad": 100,
        "damping_nm_s_per_rad": 0,
        "reference": "trajectory",
        "equilibrium_angle_deg": None,
        "transition_s": 0.05,
    },
    {
        "start_percent": 60,
        "end_percent": 100,
        "stiffness_nm_per_rad": 25,
        "damping_nm_s_per_rad": 0,
        "reference": "trajectory",
        "equilibrium_angle_deg": None,
        "transition_s": 0.05,
    },
]


@pytest.fixture(autouse=True)
def cheap_argon2(monkeypatch: pytest.MonkeyPatch) -> None:
    """Argon2id still, with a small cost so that each test's logins take milliseconds, not seconds."""
    import backend.passwords

    monkeypatch.setattr(
        backend.passwords, "_HASHER", PasswordHasher(time_cost=1, memory_cost=1024, parallelism=1)
    )


def make_env(tmp_path: Path, controller: FakeController) -> Env:
    """The backend on a SQLite file in `tmp_path`, talking to `controller`, one account per role."""
    clock = FakeClock()
    app = create_app(settings_for(tmp_path), controller, clock=clock, pump=False)
    svc: Services = app.state.services
    e = Env(app, svc, controller, clock, tmp_path)
    for role in Role:
        e.add_account(role.value, role)
    return e


@pytest.fixture
def env(tmp_path: Path) -> Iterator[Env]:
    e = make_env(tmp_path, FakeController())
    yield e
    e.svc.store.close()


IDLE_ASSESSMENT = {"kind": "", "state": "idle", "progress": 0.0, "message": "", "has_result": False}


class AssessingController(FakeController):
    """The stand-in that also assesses: it re-validates ASSESS with the controller's own parser and
    answers with the real procedure's figures on the lockstep twin (controller/assess/twin.py), so
    what is stored is what an assessment measures, not typed figures."""

    __test__ = False

    def __init__(self) -> None:
        super().__init__()
        self.assessment: dict[str, Any] = dict(IDLE_ASSESSMENT)
        self.status["assessment"] = self.assessment
        self.result: dict[str, Any] | None = None
        self.limits = AssessmentLimits(-0.09, 2.0, 10.0, 4.0)

    def request(
        self, kind: CommandKind, args: Mapping[str, Any] | None = None, timeout_s: float = 1.0
    ) -> LinkReply:
        args = dict(args or {})
        if kind is CommandKind.SET_LIMITS:
            self.limits = replace(self.limits, torque_limit_nm=float(args["torque_limit_nm"]))
        if kind is not CommandKind.ASSESS:
            return super().request(kind, args, timeout_s)
        self.commands.append((kind, args))
        if set(args) == {"result"}:
            return LinkReply(
                self.result is not None, "" if self.result else "result: none yet", {"result": self.result}
            )
        try:
            self.spec = parse_request(args, self.limits)
        except CommandRejected as exc:
            return LinkReply(False, exc.reason)
        self.assessment |= {"kind": args["kind"], "state": "running", "progress": 0.3, "message": "sweeping"}
        return LinkReply(True, "", {"assessment": dict(self.assessment)})

    def finish(self, env: Env) -> None:
        """The procedure's end, with the real figures of the spastic patient on the twin."""
        result = assess_twin(SPASTIC, self.spec.kind)
        self.result = result | {"finished_unix_s": env.svc.clock() + 1.0}
        self.assessment |= {"state": "succeeded", "progress": 1.0, "message": "done", "has_result": True}


DAY_S = 86_400.0
#: Samples of each recorded session of `progress_record` (200 Hz).
SESSION_SAMPLES = (1000, 1200)
#: The support per phase (N m/rad) of bounds ASSIST_BOUNDS that assist-as-needed starts from.
ASSIST_BOUNDS = [
    {"min_nm_per_rad": 60.0, "max_nm_per_rad": 120.0},
    {"min_nm_per_rad": 10.0, "max_nm_per_rad": 60.0},
]


def assisted_support(cycle: int, stance: bool) -> float:
    """The stand-in's adapted support: stance support falls as the walker follows, swing rises."""
    return max(60.0, 100.0 - 4.0 * cycle) if stance else min(45.0, 25.0 + 3.0 * cycle)


@dataclass
class ProgressRecord:
    env: Env
    patient: dict[str, Any]
    #: velocity resistance on day 0, range of motion on day 3.
    assessment_ids: tuple[int, int]
    #: On the schedule as saved (day 1), then with assist-as-needed (day 2).
    fixed_session: int
    assisted_session: int


def assess(env: Env, client: TestClient, patient_id: int, kind: str) -> int:
    controller = env.controller
    assert isinstance(controller, AssessingController)
    started = client.post(f"/api/patients/{patient_id}/assessments", json={"kind": kind})
    assert started.status_code == 201, started.text
    controller.finish(env)
    done = client.get(f"/api/assessments/{started.json()['id']}").json()
    assert done["state"] == "succeeded", done
    return int(done["id"])


def record_session(
    env: Env, client: TestClient, patient_id: int, version_id: int, samples: int, *, assist: bool
) -> int:
    created = client.post(
        "/api/sessions",
        json={"patient_id": patient_id, "schedule_version_id": version_id, "mode": "variable_impedance",
              "device": "simulated"},
    )  # fmt: skip
    assert created.status_code == 201, created.text
    sid = created.json()["id"]
    assert client.post(f"/api/sessions/{sid}/start").status_code == 200
    if assist:
        started = client.post(
            f"/api/sessions/{sid}/assist", json={"action": "start", "bounds": ASSIST_BOUNDS}
        )
        assert started.status_code == 200, started.text
        env.controller.adapted = assisted_support
    env.controller.produce(samples)
    env.pump()
    env.controller.adapted = None
    env.clock.advance(samples / env.controller.rate_hz)
    assert client.post(f"/api/sessions/{sid}/stop").status_code == 200
    return int(sid)


@pytest.fixture
def progress_record(tmp_path: Path) -> Iterator[ProgressRecord]:
    """A patient with recorded sessions on a real SQLite file: an assessment, a session on the
    schedule, a session with assist-as-needed a day later, and a range-of-motion assessment after."""
    e = make_env(tmp_path, AssessingController())
    client = e.client(Role.CLINICIAN)
    patient = e.create_patient(client, first_name="Joana", last_name="Zimmermann", knee_max_deg=110.0)
    first = assess(e, client, patient["id"], "velocity_resistance")
    version = client.post(
        f"/api/patients/{patient['id']}/schedules", json={"name": "gait", "phases": e.phases()}
    ).json()["latest"]["id"]
    e.clock.advance(DAY_S)  # a day later (and signed in again)
    fixed = record_session(
        e, e.client(Role.CLINICIAN), patient["id"], version, SESSION_SAMPLES[0], assist=False
    )
    e.clock.advance(DAY_S)
    assisted = record_session(
        e, e.client(Role.CLINICIAN), patient["id"], version, SESSION_SAMPLES[1], assist=True
    )
    e.clock.advance(DAY_S)
    second = assess(e, e.client(Role.CLINICIAN), patient["id"], "range_of_motion")
    yield ProgressRecord(e, patient, (first, second), fixed, assisted)
    e.svc.store.close()
