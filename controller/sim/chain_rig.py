"""The one lockstep path: the controller's own ControlChain driving the simulated orthosis.

Per tick, as in the controller process (controller/runtime.py) but without bus or sleeping:
SYNC on `LockstepDriveIO` (last command applied, feedback latched) -> `ControlChain.tick` (sensing,
mode, impedance law, torque controller) -> the set-point [rad/s] is clamped to the motor's range,
turned into the drive's whole rpm (`DriveUnits.setpoint_rpm`) and written -> the physics advance one
period.

What drives the motor is chosen explicitly (`RigDrive`): the chain's torque loop, a direct motor
velocity set-point (the torque loop bypassed: procedures that position the motor, CEP 2015 sec. 3.1),
or nothing (power stage off). While the chain does not drive, it keeps sensing; when it takes over
it is told the set-point in force (`ControlChain.applied_command`) so that it continues bumplessly.
"""

from __future__ import annotations

import math

from controller.contract.orthosis import ORTHOSIS
from controller.control.chain import ControlChain, TickOutput
from controller.control.drive_units import RAD_PER_S_PER_RPM
from controller.device.drive_io import RigDrive
from controller.errors import CommandRejected, ConfigurationError
from controller.plant.orthosis import SimulatedOrthosis
from controller.sim.lockstep import (
    CW_ENABLE_OPERATION,
    CW_SHUTDOWN,
    LockstepDriveIO,
    SimulatedClock,
)

_CHAIN = RigDrive.CHAIN
_VELOCITY = RigDrive.VELOCITY
_OFF = RigDrive.OFF
_MAX_RAD_PER_S = ORTHOSIS.motor_max_speed_rad_per_s


class LockstepRig:
    """`ControlChain` + `LockstepDriveIO` + `SimulatedOrthosis`, stepped one loop period at a time."""

    __slots__ = (
        "_drive",
        "_measure",
        "_sent_rpm",
        "_setpoint_rpm",
        "_velocity_rad_per_s",
        "chain",
        "clock",
        "dt_s",
        "io",
        "last_output",
        "orthosis",
    )

    def __init__(
        self, orthosis: SimulatedOrthosis, chain: ControlChain, clock: SimulatedClock | None = None
    ) -> None:
        self.orthosis = orthosis
        self.chain = chain
        self.clock = clock if clock is not None else SimulatedClock(orthosis.time_s)
        self.io = LockstepDriveIO(orthosis, self.clock)
        self._measure = chain.sensing.units.measurement  # counts, rpm and mA to SI, as on the bus
        self._setpoint_rpm = chain.sensing.units.setpoint_rpm  # and the set-point back to rpm
        self.dt_s = chain.dt_s
        self._drive = RigDrive.OFF
        self._velocity_rad_per_s = 0.0
        self._sent_rpm = 0
        self.last_output: TickOutput | None = None

    @property
    def drive(self) -> RigDrive:
        return self._drive

    @property
    def sent_rpm(self) -> int:
        """The set-point written at the last tick (the drive's units: whole rpm)."""
        return self._sent_rpm

    @property
    def sent_rad_per_s(self) -> float:
        """The set-point in force since the last tick, as the drive has it (whole rpm), in rad/s."""
        return self._sent_rpm * RAD_PER_S_PER_RPM

    def drive_with_chain(self) -> None:
        """The torque loop takes over from the set-point now in force."""
        if self._drive is RigDrive.CHAIN:
            return
        self._drive = RigDrive.CHAIN
        self.chain.enable()
        self.chain.applied_command(self.sent_rad_per_s)

    def drive_velocity(self, velocity_rad_per_s: float) -> None:
        """Direct motor velocity set-point (motor shaft, rad/s); the chain keeps sensing only."""
        if not math.isfinite(velocity_rad_per_s):
            raise CommandRejected(
                f"velocity_rad_per_s={velocity_rad_per_s}: must be finite", field="velocity_rad_per_s"
            )
        self._drive = RigDrive.VELOCITY
        self._velocity_rad_per_s = velocity_rad_per_s
        self.chain.disable()

    def power_off(self) -> None:
        self._drive = RigDrive.OFF
        self.chain.disable()

    def step(self) -> TickOutput:
        """One SYNC cycle: the command computed now takes effect at the next SYNC, as on the bus."""
        io = self.io
        clock = self.clock
        io.sync()
        # LockstepDriveIO.read_feedback() and SimulatedClock.now_s() / .advance() read directly:
        # the rig's period is the chain's, checked finite and > 0 when the chain was built.
        out = self.chain.tick(self._measure(io._feedback), clock._t)
        drive = self._drive
        if drive is _CHAIN:
            velocity = out.motor_velocity_command_rad_per_s
        elif drive is _VELOCITY:
            velocity = self._velocity_rad_per_s
        else:
            velocity = 0.0
        # max(-MAX, min(MAX, velocity)), as comparisons
        top = _MAX_RAD_PER_S
        clamped = top if velocity > top else (-top if velocity < -top else velocity)
        if drive is _CHAIN and clamped != velocity:
            self.chain.applied_command(clamped)
        # round(), without the builtin's special-method lookup
        sent = self._setpoint_rpm(clamped).__round__()
        self._sent_rpm = sent
        io.write_setpoint(CW_SHUTDOWN if drive is _OFF else CW_ENABLE_OPERATION, sent)
        dt = self.dt_s
        self.orthosis.step(dt)
        clock._t += dt
        self.last_output = out
        return out

    def run(self, duration_s: float) -> list[TickOutput]:
        """Step for `duration_s` of simulated time; every tick's output."""
        if not (math.isfinite(duration_s) and duration_s >= 0.0):
            raise ConfigurationError(f"duration_s={duration_s}: must be finite and >= 0")
        return [self.step() for _ in range(round(duration_s / self.dt_s))]
