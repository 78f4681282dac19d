"""Stop reactions on the lockstep twin: the knee torque a stop leaves, at any phase of the exercise.

bench/bench_stop_reactions.py measures the reactions on the real processes (`genu sim` and the
controller over the bus), two phases of the gait cycle per row. Here the controller's own
`ControlChain` drives the simulated orthosis through the one lockstep path (controller.sim.chain_rig),
without bus or wall clock, so a stop can be caused at many phases of the exercise in seconds. What
each reaction does after the fault is modelled at the rig, one loop period at a time:

- compliant stop (the supervisor's): the desired torque clamped to zero, the torque loop keeps
  regulating zero interaction torque; the power stage off after `COMPLIANT_STOP_MAX_S`;
- quick stop (the drive's, 0x605A = 2): the set-point ramped to rest at the configured quick-stop
  deceleration (0x6085), then switch on disabled (power stage off);
- power off: the power stage off at once (the drive's own reaction to over-current);
- controller lost (kill -9, frozen loop): the drive keeps the last set-point until its heartbeat
  consumer expires, then its fault reaction (the quick-stop ramp, then fault: power stage off), as
  the simulated EPOS 24/5 does (controller/device/sim_node.py);
- guard: a second master on the bus that takes over when the consumer window ends and runs the
  zero-torque loop of a compliant stop (not built: the figure a second line of defence would buy).

The spring torque is the physics' own (ground truth). The ramp is applied per loop period (a
staircase of 5 ms steps at 200 Hz) where the drive ramps every millisecond.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from enum import StrEnum

from controller.control.chain import TickOutput
from controller.control.drive_units import RAD_PER_S_PER_RPM
from controller.control.gait_reference import GaitReference
from controller.control.impedance import ImpedanceParameters
from controller.control.torque_signals import SineTorque
from controller.device.drive_configuration import DriveConfiguration
from controller.device.drive_io import RigDrive
from controller.errors import ConfigurationError
from controller.identify.lockstep_dut import LockstepDut
from controller.modes import ControlMode, PatientBehaviour
from controller.plant.leg import THIGH_STANDING_RAD
from controller.plant.orthosis import SimulatedOrthosis
from controller.plant.parameters import PlantParameters, default_parameters
from controller.plant.patient import STANDING_BEHAVIOURS, make_patient
from controller.safety.compliant_stop import COMPLIANT_STOP_MAX_S
from controller.safety.drive_protection import CONTROLLER_HEARTBEAT_SIZING_MS, HEARTBEAT_PERIODS_TO_TIMEOUT
from controller.safety.faults import FaultReaction


class TwinStop(StrEnum):
    COMPLIANT_STOP = FaultReaction.COMPLIANT_STOP.value
    QUICK_STOP = FaultReaction.QUICK_STOP.value
    POWER_OFF = FaultReaction.POWER_OFF.value
    CONTROLLER_LOST = "controller_lost"  # the drive's heartbeat consumer alone
    GUARD = "guard"  # a second master's zero-torque loop after the consumer window


#: The twin's stop for each supervisor reaction it models (the protective stop is not modelled).
STOP_OF_REACTION: dict[FaultReaction, TwinStop] = {
    FaultReaction.COMPLIANT_STOP: TwinStop.COMPLIANT_STOP,
    FaultReaction.QUICK_STOP: TwinStop.QUICK_STOP,
    FaultReaction.POWER_OFF: TwinStop.POWER_OFF,
}

#: The drive's heartbeat consumer window as `genu controller` configures it (controller.app).
CONSUMER_WINDOW_S = HEARTBEAT_PERIODS_TO_TIMEOUT * CONTROLLER_HEARTBEAT_SIZING_MS / 1000.0
#: The quick-stop deceleration the master writes (0x6085), rpm/s.
QUICK_STOP_DECELERATION_RPM_PER_S = float(DriveConfiguration().quick_stop_deceleration_rpm_per_s)
#: Watch time after the fault, as the bench's (bench/bench_stop_reactions.py WATCH_S).
WATCH_S = 2.0


@dataclass(frozen=True, slots=True)
class TwinExercise:
    """A patient and the mode the stop interrupts. The fault comes `settle_s` after the start (the
    patient's 1.5 s fade-in and more) plus a phase of `cycle_s`, the span the fault phases cover."""

    patient: PatientBehaviour
    mode: ControlMode
    cycle_s: float
    settle_s: float
    impedance: ImpedanceParameters | None = None
    equilibrium_angle_rad: float | None = None
    signal: SineTorque | None = None


#: The bench's exercises (bench/bench_stop_reactions.py EXERCISES), for the chain.
EXERCISES: dict[str, TwinExercise] = {
    "walker": TwinExercise(PatientBehaviour.WALKER, ControlMode.TRANSPARENT, cycle_s=3.0, settle_s=4.0),
    "resisting": TwinExercise(
        PatientBehaviour.RESISTING,
        ControlMode.FIXED_IMPEDANCE,
        cycle_s=1.0,
        settle_s=2.5,
        impedance=ImpedanceParameters(15.0, 1.0),
        equilibrium_angle_rad=0.6,
    ),
    "spastic": TwinExercise(
        PatientBehaviour.SPASTIC,
        ControlMode.TORQUE_TRACKING,
        cycle_s=2.0,
        settle_s=2.5,
        signal=SineTorque(amplitude_nm=6.0, frequency_hz=0.5),
    ),
}


@dataclass(frozen=True, slots=True)
class StopOutcome:
    exercise: str
    stop: TwinStop
    fault_at_s: float  # exercise time of the fault, s
    peak_before_nm: float  # the last cycle before the fault
    peak_after_nm: float  # from the fault for the watch time
    knee_travel_after_rad: float


def _plant(gear_efficiency: float | None) -> PlantParameters:
    params = default_parameters(3)
    if gear_efficiency is None:
        return params
    return replace(params, drive=replace(params.drive, gear_efficiency=gear_efficiency))


def run_stop(
    exercise: str,
    stop: TwinStop,
    phase: float,
    *,
    watch_s: float = WATCH_S,
    gear_efficiency: float | None = None,
    observe: Callable[[float, TickOutput], None] | None = None,
) -> StopOutcome:
    """Run `exercise`, cause the stop at `phase` (0-1) of its cycle after its settling time, watch it;
    `observe(t since the fault s, tick)` sees every watched tick."""
    if not (math.isfinite(phase) and 0.0 <= phase <= 1.0):
        raise ConfigurationError(f"phase={phase}: must lie in [0, 1]")
    ex = EXERCISES[exercise]
    params = _plant(gear_efficiency)
    orthosis = SimulatedOrthosis(params, make_patient(ex.patient), knee_angle_rad=0.1)
    if ex.patient in STANDING_BEHAVIOURS:
        orthosis.set_thigh_angle(THIGH_STANDING_RAD)
    dut = LockstepDut(orthosis=orthosis, params=params)
    chain, rig = dut.chain, dut.rig
    if ex.mode is ControlMode.TRANSPARENT:
        chain.set_reference(GaitReference(cycle_time_s=ex.cycle_s))
    chain.set_mode(
        ex.mode, signal=ex.signal, impedance=ex.impedance, equilibrium_angle_rad=ex.equilibrium_angle_rad
    )
    rig.drive_with_chain()
    chain.enable()
    dt = rig.dt_s
    fault_at_s = ex.settle_s + phase * ex.cycle_s
    before = 0.0
    for k in range(round(fault_at_s / dt)):
        rig.step()
        if (k + 1) * dt >= fault_at_s - ex.cycle_s:
            before = max(before, abs(orthosis.true_spring_torque_nm))
    held_rpm = float(rig.sent_rpm)
    after, knees = 0.0, []
    powered = True
    ramping = stop is TwinStop.QUICK_STOP
    if stop in (TwinStop.COMPLIANT_STOP, TwinStop.GUARD):
        chain.set_desired_torque_limiter(lambda _tau: 0.0)  # the supervisor's clamp in a stop
    if stop is TwinStop.POWER_OFF:
        rig.power_off()
        orthosis.set_power_stage(False)  # at once: the drive's own reaction, not a next-SYNC command
        powered = False
    for k in range(round(watch_s / dt)):
        t = k * dt
        if stop in (TwinStop.CONTROLLER_LOST, TwinStop.GUARD) and t < CONSUMER_WINDOW_S:
            rig.drive_velocity(held_rpm * RAD_PER_S_PER_RPM)  # the last RPDO stays in force
        elif stop is TwinStop.CONTROLLER_LOST and powered:
            ramping = True
        elif stop is TwinStop.GUARD and rig.drive is not RigDrive.CHAIN:
            rig.drive_with_chain()  # the second master takes over, bumplessly from the set-point held
        if stop is TwinStop.COMPLIANT_STOP and powered and t >= COMPLIANT_STOP_MAX_S:
            ramping = False
            rig.power_off()
            orthosis.set_power_stage(False)
            powered = False
        if ramping and powered:
            step = QUICK_STOP_DECELERATION_RPM_PER_S * dt
            held_rpm = 0.0 if abs(held_rpm) <= step else held_rpm - math.copysign(step, held_rpm)
            rig.drive_velocity(held_rpm * RAD_PER_S_PER_RPM)
            if held_rpm == 0.0:  # at rest: switch on disabled (quick stop) or fault (fault reaction)
                rig.power_off()
                orthosis.set_power_stage(False)
                powered = False
        tick = rig.step()
        if observe is not None:
            observe(t, tick)
        after = max(after, abs(orthosis.true_spring_torque_nm))
        knees.append(orthosis.true_knee_angle_rad)
    return StopOutcome(
        exercise=exercise,
        stop=stop,
        fault_at_s=fault_at_s,
        peak_before_nm=before,
        peak_after_nm=after,
        knee_travel_after_rad=max(knees) - min(knees),
    )


def worst_over_cycle(
    exercise: str,
    stop: TwinStop,
    phases: int,
    *,
    watch_s: float = WATCH_S,
    gear_efficiency: float | None = None,
) -> tuple[StopOutcome, list[StopOutcome]]:
    """The stop caused at `phases` phases spread over the cycle: the worst outcome and all of them."""
    if phases < 1:
        raise ConfigurationError(f"phases={phases}: must be at least 1")
    runs = [
        run_stop(exercise, stop, k / phases, watch_s=watch_s, gear_efficiency=gear_efficiency)
        for k in range(phases)
    ]
    return max(runs, key=lambda r: r.peak_after_nm), runs
