"""An assist-as-needed session on the lockstep twin: a standing walker (fresh or tiring) in
variable impedance, the assist adapting the schedule each gait cycle, every tick kept.

With trajectory timing the walker starts with the reference (both at heel strike at t = 0); with
online timing the session starts as the console runs it: the spring enabled on a held leg, the
walker chosen a second later and setting the pace, the assist started `assist_after_s` after that.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from controller.assist.assist_as_needed import AssistAsNeeded, AssistSettings, PhaseBounds
from controller.contract.enums import GaitTiming
from controller.control.gait_reference import GaitReference
from controller.control.schedule import PhaseSpec, StiffnessSchedule
from controller.identify.lockstep_dut import LockstepDut
from controller.modes import ControlMode
from controller.plant.leg import THIGH_STANDING_RAD
from controller.plant.orthosis import SimulatedOrthosis
from controller.plant.parameters import default_parameters
from controller.plant.patient import HeldPatient, Patient

#: The walker's own gait (patient.py WalkerParameters: a 3 s cycle), which the reference follows.
CYCLE_S = 3.0
START_NM_PER_RAD = 40.0
BOUNDS = PhaseBounds(10.0, 80.0)


def two_phase(stance: float, swing: float) -> StiffnessSchedule:
    return StiffnessSchedule(
        (
            PhaseSpec(0.0, 60.0, stance, 0.0, transition_s=0.2),
            PhaseSpec(60.0, 100.0, swing, 0.0, transition_s=0.2),
        )
    )


@dataclass(frozen=True, slots=True)
class AssistedRun:
    t_s: npt.NDArray[np.float64]
    stiffness_nm_per_rad: npt.NDArray[np.float64]
    desired_torque_nm: npt.NDArray[np.float64]
    #: reference - knee, rad: with the stiffness, the desired torque's spring term.
    error_rad: npt.NDArray[np.float64]
    assist: AssistAsNeeded


def run_assisted(
    patient: Patient,
    duration_s: float,
    *,
    adapt: bool = True,
    timing: GaitTiming = GaitTiming.TRAJECTORY,
    assist_after_s: float = 3.0,
    stops_at_s: float | None = None,
) -> AssistedRun:
    """`stops_at_s`: the walker stops there (a held leg), seconds after the run starts."""
    online = timing is GaitTiming.ONLINE
    plant = default_parameters(3)
    orthosis = SimulatedOrthosis(plant, HeldPatient() if online else patient, knee_angle_rad=0.1)
    orthosis.set_thigh_angle(THIGH_STANDING_RAD)
    dut = LockstepDut(orthosis=orthosis)
    chain = dut.chain
    chain.set_reference(GaitReference(cycle_time_s=CYCLE_S))
    schedule = two_phase(START_NM_PER_RAD, START_NM_PER_RAD)
    chain.load_schedule(schedule)
    chain.set_mode(ControlMode.VARIABLE_IMPEDANCE, gait_timing=timing)
    dut.rig.drive_with_chain()
    chain.enable()
    rate = dut.loop_rate_hz
    if online:
        for _ in range(round(rate)):
            dut.rig.step()
        orthosis.set_patient(patient)
    start_s = orthosis.time_s + (assist_after_s if online else 0.0)
    assist = AssistAsNeeded(schedule, (BOUNDS, BOUNDS), AssistSettings())
    assist.freeze(not adapt)
    t, k, tau, err = [], [], [], []
    for i in range(round(duration_s * rate)):
        if stops_at_s is not None and i == round(stops_at_s * rate):
            orthosis.set_patient(HeldPatient())
        out = dut.rig.step()
        if out.t_s >= start_s:
            new = assist.observe(out)
            if new is not None:
                chain.load_schedule(new)
        t.append(out.t_s)
        k.append(out.stiffness_nm_per_rad)
        tau.append(out.desired_torque_nm)
        err.append(out.reference_angle_rad - out.knee_angle_rad)
    return AssistedRun(np.array(t), np.array(k), np.array(tau), np.array(err), assist)
