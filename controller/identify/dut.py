"""The device under test: what every characterization procedure drives, simulated or real.

A procedure applies a command, steps one loop period and reads a sample; it never knows whether the
lockstep simulator (controller.identify.lockstep_dut) or the running controller process answers.
The knee fixture says what holds the knee during a test: a clamp (spring calibration, torque
bandwidth with the output fixed, CEP 2015 sec. 3.1 and 4.3.1), nothing (backlash centring), or an
imposed motion (damping and stiffness control, CEP 2015 sec. 4.4; motor impedance, Kong 2009
sec. V-B, where a second, stiff motor moved the output). On the real device a person or a rig
provides the fixture; the procedure asks for it through its progress message.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from controller.contract.motion import ImposedMotion
from controller.control.torque_signals import TorqueSignal
from controller.errors import ConfigurationError


def _finite(name: str, value: float) -> None:
    if not math.isfinite(value):
        raise ConfigurationError(f"{name}={value}: must be finite")


@dataclass(frozen=True, slots=True)
class MotorVelocity:
    """Drive the motor directly at a velocity set-point (torque loop bypassed), motor shaft rad/s."""

    velocity_rad_per_s: float

    def __post_init__(self) -> None:
        _finite("velocity_rad_per_s", self.velocity_rad_per_s)


@dataclass(frozen=True, slots=True)
class DesiredTorque:
    """Torque loop closed on this desired torque (positive flexes the knee)."""

    torque_nm: float

    def __post_init__(self) -> None:
        _finite("torque_nm", self.torque_nm)


@dataclass(frozen=True, slots=True)
class TrackedSignal:
    """Torque loop tracking one of the controller's generators (sine, chirp, step; CEP 2015 sec. 5.1),
    its time starting when the command is applied: the torque-tracking mode as the console runs it."""

    signal: TorqueSignal


@dataclass(frozen=True, slots=True)
class Impedance:
    """Impedance law in cascade with the torque loop (CEP 2015 sec. 4.4)."""

    stiffness_nm_per_rad: float
    damping_nm_s_per_rad: float
    reference_angle_rad: float = 0.0

    def __post_init__(self) -> None:
        for name in ("stiffness_nm_per_rad", "damping_nm_s_per_rad", "reference_angle_rad"):
            _finite(name, getattr(self, name))
        if self.stiffness_nm_per_rad < 0.0 or self.damping_nm_s_per_rad < 0.0:
            raise ConfigurationError(
                f"stiffness_nm_per_rad={self.stiffness_nm_per_rad}, damping_nm_s_per_rad="
                f"{self.damping_nm_s_per_rad}: must be >= 0"
            )


@dataclass(frozen=True, slots=True)
class Idle:
    """Power stage off."""


DutCommand = MotorVelocity | DesiredTorque | TrackedSignal | Impedance | Idle


@dataclass(frozen=True, slots=True)
class DutSample:
    """One loop tick as a procedure sees it."""

    t_s: float
    motor_position_counts: int
    output_position_counts: int
    motor_velocity_rad_per_s: float  # as the drive measured it (0x606C)
    knee_angle_rad: float
    knee_velocity_rad_per_s: float
    desired_torque_nm: float  # what the torque loop was asked this tick (0 for motor velocity)
    measured_torque_nm: float  # the controller's spring-based estimate (filtered)
    motor_velocity_command_rad_per_s: float  # the set-point sent this tick
    # Torque from an independent reference: an external torque sensor when one is fitted (CEP 2015
    # used an ATI Gamma SI-65-5), the simulator's ground truth otherwise; None when neither exists.
    reference_torque_nm: float | None


#: Knee angle (rad) and velocity (rad/s) as functions of the test's time (s).
MotionProfile = Callable[[float], tuple[float, float]]


@dataclass(frozen=True, slots=True)
class HeldKnee:
    """The knee clamped still."""


@dataclass(frozen=True, slots=True)
class FreeKnee:
    """Nothing holds the knee (the leg hangs in the orthosis, relaxed)."""


@dataclass(frozen=True, slots=True)
class ImposedKneeMotion:
    """A stiff external motion of the output (a person, or a second motor as in Kong 2009 sec. V-B).

    `motion` is a plain description (controller/contract/motion.py), so the lockstep twin and the
    simulator's control endpoint impose the same profile; on the real device a rig follows it.
    """

    motion: ImposedMotion
    description: str


KneeFixture = HeldKnee | FreeKnee | ImposedKneeMotion


class DeviceUnderTest(Protocol):
    """A device a characterization procedure can drive, one loop period at a time."""

    @property
    def loop_rate_hz(self) -> float: ...

    @property
    def has_reference_torque(self) -> bool:
        """True when `DutSample.reference_torque_nm` carries a value."""
        ...

    def set_fixture(self, fixture: KneeFixture) -> None:
        """Hold, free or move the knee; test time restarts at 0 for an imposed motion."""
        ...

    def apply(self, command: DutCommand) -> None:
        """The command for the coming loop periods."""
        ...

    def step(self) -> None:
        """Advance one loop period."""
        ...

    def read(self) -> DutSample:
        """The sample of the last period."""
        ...


def run_for(dut: DeviceUnderTest, duration_s: float) -> list[DutSample]:
    """Step `dut` for `duration_s` with the current command and return every sample."""
    ticks = round(duration_s * dut.loop_rate_hz)
    out: list[DutSample] = []
    for _ in range(ticks):
        dut.step()
        out.append(dut.read())
    return out
