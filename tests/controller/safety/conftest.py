"""Fixtures for the safety supervisor tests: a steppable clock and a tick bench."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import pytest

from controller.modes import ControlMode
from controller.safety import SafetyInputs, SafetyLimits, SafetyOutput, SafetySupervisor
from controller.settings import ControllerSettings

TICK_S = 0.005  # 200 Hz, the paper's loop rate (CEP 2015 sec. 5)


class FakeClock:
    """A clock the test steps by hand."""

    def __init__(self, t_s: float = 100.0) -> None:
        self.t_s = t_s
        self.on_read: Callable[[], None] | None = None

    def __call__(self) -> float:
        if self.on_read is not None:
            hook, self.on_read = self.on_read, None
            hook()
        return self.t_s

    def advance(self, dt_s: float) -> None:
        self.t_s += dt_s


def nominal_inputs(**overrides: Any) -> SafetyInputs:
    """A healthy tick during a session: everything well inside its limits."""
    values: dict[str, Any] = {
        "mode": ControlMode.TRANSPARENT,
        "knee_angle_rad": 0.5,
        "knee_velocity_rad_per_s": 0.0,
        "deflection_rad": 0.0,
        "measured_torque_nm": 0.0,
        "motor_position_counts": 0,
        "output_position_counts": 0,
        "desired_torque_nm": 0.0,
        "motor_velocity_command_rad_per_s": 0.0,
        "feedback_fresh": True,
        "time_since_drive_heartbeat_s": 0.01,
        "consecutive_overruns": 0,
        "time_since_console_s": 0.1,
        "time_since_backend_s": 0.1,
        "session_active": True,
        "enable_requested": False,
        "drive_verified": True,
        "calibration_loaded": True,
        "emcy_codes": (),
    }
    values.update(overrides)
    return SafetyInputs(**values)


class Bench:
    """A supervisor, its clock, and an ideal drive whose motor follows the velocity actually sent."""

    def __init__(self, limits: SafetyLimits, clock: FakeClock) -> None:
        self.clock = clock
        self.supervisor = SafetySupervisor(limits, clock=clock)
        self.motor_counts = 0.0
        self.last_rad_per_s = 0.0
        self.base = nominal_inputs()
        self.outputs: list[SafetyOutput] = []

    def tick(self, **overrides: Any) -> SafetyOutput:
        self.clock.advance(TICK_S)
        self.motor_counts += self.last_rad_per_s / (2.0 * math.pi) * 4096 * TICK_S
        fields = {"motor_position_counts": round(self.motor_counts), **overrides}
        inputs = self.base._replace(**fields)
        out = self.supervisor.check(inputs)
        self.last_rad_per_s = out.allowed_motor_velocity_rad_per_s
        self.outputs.append(out)
        return out

    def run(self, duration_s: float, **overrides: Any) -> SafetyOutput:
        out = self.tick(**overrides)
        for _ in range(round(duration_s / TICK_S) - 1):
            out = self.tick(**overrides)
        return out

    def enable_and_reach_active(self, **overrides: Any) -> SafetyOutput:
        self.tick(**overrides)  # INHIBITED -> READY
        self.supervisor.enable()
        return self.run(1.2, **overrides)

    def all_faults(self) -> list[str]:
        return [record.code.value for out in self.outputs for record in out.new_faults]


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


@pytest.fixture
def limits() -> SafetyLimits:
    return SafetyLimits.from_settings(ControllerSettings())


@pytest.fixture
def bench(limits: SafetyLimits, clock: FakeClock) -> Bench:
    return Bench(limits, clock)


@pytest.fixture
def make_inputs() -> Callable[..., SafetyInputs]:
    return nominal_inputs


@pytest.fixture
def make_bench(limits: SafetyLimits) -> Callable[..., Bench]:
    """Fresh benches inside one test (hypothesis examples, parametrised sequences)."""

    def build(custom: SafetyLimits | None = None) -> Bench:
        return Bench(custom or limits, FakeClock())

    return build
