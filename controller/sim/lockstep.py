"""Lockstep path: the control chain against the simulated orthosis, no bus, no sleeping.

`LockstepDriveIO` implements controller.device.drive_io.DriveIO directly on a DrivePhysics: the
feedback is latched at each SYNC in the drive's raw units (integer counts, rpm, mA) and a command
written during a tick takes effect at the next SYNC, which is the one-tick transport delay of the
SYNC / TPDO / RPDO cycle on the real bus (EPOS RPDOs on SYNC, CiA 301). `run_lockstep` alternates
SYNC, controller tick and physics for a given simulated duration as fast as the CPU allows.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from controller.contract.orthosis import ORTHOSIS
from controller.device.drive_io import DriveCommand, DriveFeedback
from controller.errors import ConfigurationError
from controller.plant.orthosis import RAD_PER_S_PER_RPM, SimulatedOrthosis
from controller.records import builder

# CiA 402 controlword / statusword values the lockstep drive understands (EPOS 24/5 firmware spec).
CW_SHUTDOWN = 0x0006
CW_SWITCH_ON = 0x0007
CW_ENABLE_OPERATION = 0x000F
CW_QUICK_STOP = 0x0002
CW_FAULT_RESET = 0x0080
SW_SWITCH_ON_DISABLED = 0x0040
SW_READY_TO_SWITCH_ON = 0x0021
SW_SWITCHED_ON = 0x0023
SW_OPERATION_ENABLED = 0x0037
SW_QUICK_STOP_ACTIVE = 0x0017
SW_FAULT = 0x0008

#: The EPOS velocity set-point range (RE 40 maximum speed).
MAX_TARGET_RPM = round(ORTHOSIS.motor_max_speed_rpm)

# One feedback record per SYNC: built without the frozen dataclass's per-field setattr.
_make_feedback = builder(DriveFeedback)


class SimulatedClock:
    """Simulated time for the lockstep run; the controller chain reads it as its clock."""

    __slots__ = ("_t",)

    def __init__(self, start_s: float = 0.0) -> None:
        if not math.isfinite(start_s):
            raise ConfigurationError(f"start_s={start_s}: must be finite")
        self._t = start_s

    def now_s(self) -> float:
        return self._t

    def __call__(self) -> float:
        return self._t

    def advance(self, dt_s: float) -> None:
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise ConfigurationError(f"dt_s={dt_s}: must be finite and >= 0")
        self._t += dt_s


class LockstepDriveIO:
    """DriveIO on a SimulatedOrthosis: what an EPOS on a SYNC cycle would give and take.

    The drive state follows the controlword of the last applied command: enable operation powers
    the stage, quick stop holds zero velocity with the stage on, anything else powers it off. An
    injected overcurrent latches a fault (power off) until a fault-reset controlword.
    """

    __slots__ = (
        "_applied_cw",
        "_applied_rpm",
        "_fault",
        "_feedback",
        "_has_pending",
        "_pending_cw",
        "_pending_rpm",
        "_statusword",
        "clock",
        "orthosis",
    )

    def __init__(self, orthosis: SimulatedOrthosis, clock: SimulatedClock) -> None:
        self.orthosis = orthosis
        self.clock = clock
        # The command as its two RPDO values: received since the last SYNC, and in force.
        self._has_pending = False
        self._pending_cw = CW_SHUTDOWN
        self._pending_rpm = 0
        self._applied_cw = CW_SHUTDOWN
        self._applied_rpm = 0
        self._statusword = SW_SWITCH_ON_DISABLED
        self._fault = False
        self._feedback = self._latch()

    def _latch(self) -> DriveFeedback:
        o = self.orthosis
        # SimulatedOrthosis.motor_velocity_rpm, .current_a (but for a forced overcurrent) and
        # SimulatedClock.now_s() read directly, once per SYNC (the same arithmetic as the properties).
        # x.__round__() is round(x) without the builtin's special-method lookup.
        loop = o.loop
        current_a = o.current_a if o.overcurrent_forced else (loop.current_a if o.powered else 0.0)
        return _make_feedback(
            self._statusword,
            o.motor_encoder.counts(o.motor_angle_rad),
            (loop.measured_velocity_rad_per_s / RAD_PER_S_PER_RPM).__round__(),
            o.output_encoder.counts(o.knee_angle_rad),
            (current_a * 1000.0).__round__(),
            self.clock._t,
            True,
        )

    def sync(self) -> None:
        """SYNC: apply the command received since the last SYNC, then sample the TPDO set."""
        o = self.orthosis
        if self._has_pending:
            self._has_pending = False
            cw = self._applied_cw = self._pending_cw
            rpm = self._applied_rpm = self._pending_rpm
        else:
            cw = self._applied_cw
            rpm = self._applied_rpm
        # SimulatedOrthosis.overcurrent, inlined (read at every SYNC).
        if o.overcurrent_forced or abs(o.loop.current_a) > o.overcurrent_limit_a:
            self._fault = True
        if self._fault:
            if cw & CW_FAULT_RESET and not o.overcurrent:
                self._fault = False
                self._statusword = SW_SWITCH_ON_DISABLED
            else:
                self._statusword = SW_FAULT
            o.set_power_stage(False)
        elif cw & 0x000F == CW_ENABLE_OPERATION:
            if not o.powered:
                o.set_power_stage(True)
            if rpm > MAX_TARGET_RPM:
                rpm = MAX_TARGET_RPM
            elif rpm < -MAX_TARGET_RPM:
                rpm = -MAX_TARGET_RPM
            # An int from the RPDO: always finite, so the set-point goes in without a check.
            o.apply_target_velocity_rpm(float(rpm))
            self._statusword = SW_OPERATION_ENABLED
        elif cw & 0x0007 == CW_QUICK_STOP:
            o.set_power_stage(True)
            o.set_target_velocity_rpm(0.0)
            self._statusword = SW_QUICK_STOP_ACTIVE
        else:
            o.set_power_stage(False)
            self._statusword = (
                SW_SWITCHED_ON
                if cw & 0x0007 == CW_SWITCH_ON
                else (SW_READY_TO_SWITCH_ON if cw & 0x0007 == CW_SHUTDOWN else SW_SWITCH_ON_DISABLED)
            )
        self._feedback = self._latch()

    # -- DriveIO ----------------------------------------------------------------------------------

    def read_feedback(self) -> DriveFeedback:
        return self._feedback

    def write_command(self, command: DriveCommand) -> None:
        rpm = command.target_velocity_rpm
        if not math.isfinite(rpm):
            raise ConfigurationError(f"target velocity {rpm} rpm: must be finite")
        self._pending_cw = command.controlword
        self._pending_rpm = command.target_velocity_rpm
        self._has_pending = True

    def write_setpoint(self, controlword: int, target_velocity_rpm: int) -> None:
        """`write_command` without building the DriveCommand record (the lockstep rig, every tick).

        `target_velocity_rpm` is an int, as on the bus: finite by type, so not checked here.
        """
        self._pending_cw = controlword
        self._pending_rpm = target_velocity_rpm
        self._has_pending = True


TickFn = Callable[[DriveFeedback], DriveCommand]


@dataclass(frozen=True, slots=True)
class LockstepRun:
    """What a lockstep run did."""

    ticks: int
    simulated_s: float


def run_lockstep(
    tick_fn: TickFn,
    orthosis: SimulatedOrthosis,
    rate_hz: float,
    duration_s: float,
    clock: SimulatedClock | None = None,
    *,
    io: LockstepDriveIO | None = None,
) -> LockstepRun:
    """Run `tick_fn` (DriveFeedback -> DriveCommand) at `rate_hz` for `duration_s` of simulated time.

    Per tick: SYNC (last command applied, feedback sampled), controller tick, physics for one period.
    """
    if not (math.isfinite(rate_hz) and 1.0 <= rate_hz <= 20_000.0):
        raise ConfigurationError(f"rate_hz={rate_hz}: must lie in [1, 20000] Hz")
    if not (math.isfinite(duration_s) and duration_s >= 0.0):
        raise ConfigurationError(f"duration_s={duration_s}: must be finite and >= 0")
    clock = clock if clock is not None else (io.clock if io is not None else SimulatedClock())
    if io is None:
        io = LockstepDriveIO(orthosis, clock)
    elif io.orthosis is not orthosis or io.clock is not clock:
        raise ConfigurationError("io: must wrap the same orthosis and clock as the run")
    dt = 1.0 / rate_hz
    ticks = round(duration_s * rate_hz)
    sync = io.sync
    read = io.read_feedback
    write = io.write_command
    step = orthosis.step
    advance = clock.advance
    for _ in range(ticks):
        sync()
        write(tick_fn(read()))
        step(dt)
        advance(dt)
    return LockstepRun(ticks=ticks, simulated_s=ticks * dt)
