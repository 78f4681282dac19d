"""What walking loads onto the orthosis: the largest measured torque in each gait cycle of the
simulated walker against a stance / swing schedule, on the lockstep twin.

The session as the console runs it with the patient leading: variable impedance with online gait
timing on the chain's default gait reference (as on the running controller), the spring enabled
on a standing, held leg, the walker chosen a second later, and the desired torque clamped to the
patient's torque limit with the safety supervisor's clamp. The supervisor itself is left out: its
enable ramp (1 s, over before the walker sets off) and its trip; the figure is what a trip is
judged on, the controller's own estimate of the measured torque. With no stiffness at all it is
what the walker's swing puts on the SEA through its transparency; a schedule adds its spring to
that, so the figures show how close a torque limit is to a trip.
"""

from __future__ import annotations

from dataclasses import dataclass

from controller.contract.enums import GaitTiming
from controller.control.schedule import PhaseSpec, StiffnessSchedule
from controller.errors import ConfigurationError
from controller.identify.lockstep_dut import LockstepDut
from controller.modes import ControlMode, PatientBehaviour
from controller.plant.leg import THIGH_STANDING_RAD
from controller.plant.orthosis import SimulatedOrthosis
from controller.plant.parameters import default_parameters
from controller.plant.patient import HeldPatient, WalkerParameters, make_patient
from controller.safety.clamps import clamp_torque
from controller.safety.limits import SafetyLimits
from controller.settings import ControllerSettings, load

#: The simulated walker's gait cycle (CEP 2015 Fig. 18: 3 s): the figures are per this long from
#: the walker's start.
CYCLE_S = WalkerParameters().gait.cycle_time_s
#: The spring held on a standing leg this long before the walker sets off (the console's order).
HELD_S = 1.0
#: Stance is 0-60 % of the gait cycle, swing 60-100 %, as the console's two-phase schedules.
STANCE_END_PERCENT = 60.0


@dataclass(frozen=True, slots=True)
class WalkLoad:
    stance_nm_per_rad: float
    swing_nm_per_rad: float
    torque_limit_nm: float
    #: The measured torque's trip level for that limit (controller/safety/limits.py).
    trip_nm: float
    #: The largest |measured torque| in each CYCLE_S from the walker's start, N m.
    cycle_peaks_nm: tuple[float, ...]

    @property
    def settled_peak_nm(self) -> float:
        """The largest over the cycles after the first three."""
        return max(self.cycle_peaks_nm[3:])


def walk_load(
    stance_nm_per_rad: float,
    swing_nm_per_rad: float,
    *,
    torque_limit_nm: float,
    cycles: int = 8,
) -> WalkLoad:
    """`cycles` (at least 4) gait cycles of the walker against the schedule, on a controller
    configured for `torque_limit_nm` (at most the orthosis's design torque)."""
    if cycles < 4:
        raise ConfigurationError(f"cycles={cycles}: at least 4 (three setting off, one settled)")
    limits = SafetyLimits.from_settings(load(ControllerSettings, torque_limit_nm=torque_limit_nm))
    orthosis = SimulatedOrthosis(default_parameters(3), HeldPatient(), knee_angle_rad=0.1)
    orthosis.set_thigh_angle(THIGH_STANDING_RAD)
    dut = LockstepDut(orthosis=orthosis)
    chain, rig = dut.chain, dut.rig
    chain.set_desired_torque_limiter(
        lambda tau: clamp_torque(tau, chain.last_sensed.knee_angle_rad, limits)[0]
    )
    chain.load_schedule(
        StiffnessSchedule(
            (
                PhaseSpec(0.0, STANCE_END_PERCENT, stance_nm_per_rad, 0.0),
                PhaseSpec(STANCE_END_PERCENT, 100.0, swing_nm_per_rad, 0.0),
            )
        )
    )
    chain.set_mode(ControlMode.VARIABLE_IMPEDANCE, gait_timing=GaitTiming.ONLINE)
    rig.drive_with_chain()
    chain.enable()
    ticks_per_cycle = round(CYCLE_S * dut.loop_rate_hz)
    for _ in range(round(HELD_S * dut.loop_rate_hz)):
        rig.step()
    orthosis.set_patient(make_patient(PatientBehaviour.WALKER))
    peaks: list[float] = []
    for _ in range(cycles):
        peak = 0.0
        for _ in range(ticks_per_cycle):
            peak = max(peak, abs(rig.step().measured_torque_nm))
        peaks.append(peak)
    return WalkLoad(
        stance_nm_per_rad,
        swing_nm_per_rad,
        torque_limit_nm,
        limits.measured_torque_trip_nm,
        tuple(peaks),
    )
