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
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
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
from controller.link.messages import CommandKind, TelemetrySample

GAIT_CYCLE_S = 2.2  # CEP 2015 sec. 5.2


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
        self._lock = threading.Lock()

    def make_sample(self, seq: int) -> TelemetrySample:
        t = seq / self.rate_hz
        progress = (t / GAIT_CYCLE_S) % 1.0
        angle = 0.6 * (1.0 - math.cos(2 * math.pi * progress)) / 2.0
        velocity = 0.6 * math.pi / GAIT_CYCLE_S * math.sin(2 * math.pi * progress)
        stance = progress < 0.6
        k = 100.0 if stance else 25.0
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


@pytest.fixture
def env(tmp_path: Path) -> Iterator[Env]:
    clock = FakeClock()
    controller = FakeController()
    app = create_app(settings_for(tmp_path), controller, clock=clock, pump=False)
    svc: Services = app.state.services
    e = Env(app, svc, controller, clock, tmp_path)
    for role in Role:
        e.add_account(role.value, role)
    yield e
    svc.store.close()
