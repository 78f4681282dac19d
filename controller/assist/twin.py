"""An assist-as-needed session on the lockstep twin: a standing walker (fresh or tiring) in
variable impedance, the assist adapting the schedule each gait cycle, every tick kept."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from controller.assist.assist_as_needed import AssistAsNeeded, AssistSettings, PhaseBounds
from controller.control.gait_reference import GaitReference
from controller.control.schedule import PhaseSpec, StiffnessSchedule
from controller.identify.lockstep_dut import LockstepDut
from controller.modes import ControlMode
from controller.plant.leg import THIGH_STANDING_RAD
from controller.plant.orthosis import SimulatedOrthosis
from controller.plant.parameters import default_parameters
from controller.plant.patient import Patient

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
    assist: AssistAsNeeded


def run_assisted(patient: Patient, duration_s: float, *, adapt: bool = True) -> AssistedRun:
    plant = default_parameters(3)
    orthosis = SimulatedOrthosis(plant, patient, knee_angle_rad=0.1)
    orthosis.set_thigh_angle(THIGH_STANDING_RAD)
    dut = LockstepDut(orthosis=orthosis)
    chain = dut.chain
    chain.set_reference(GaitReference(cycle_time_s=CYCLE_S))
    schedule = two_phase(START_NM_PER_RAD, START_NM_PER_RAD)
    chain.load_schedule(schedule)
    assist = AssistAsNeeded(schedule, (BOUNDS, BOUNDS), AssistSettings())
    assist.freeze(not adapt)
    chain.set_mode(ControlMode.VARIABLE_IMPEDANCE)
    dut.rig.drive_with_chain()
    chain.enable()
    t, k, tau = [], [], []
    for _ in range(round(duration_s * dut.loop_rate_hz)):
        out = dut.rig.step()
        new = assist.observe(out)
        if new is not None:
            chain.load_schedule(new)
        t.append(out.t_s)
        k.append(out.stiffness_nm_per_rad)
        tau.append(out.desired_torque_nm)
    return AssistedRun(np.array(t), np.array(k), np.array(tau), assist)
