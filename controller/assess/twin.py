"""An assessment of a simulated patient on the lockstep twin, and the patient's known figures beside
what the assessment measured: what the tests and `genu bench assess` compare."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from controller.assess.gravity import LegGravity
from controller.assess.procedure import run_assessment
from controller.assess.protocol import AssessmentLimits, AssessmentSpec
from controller.contract.enums import AssessmentKind
from controller.identify.lockstep_dut import LockstepDut
from controller.plant.orthosis import SimulatedOrthosis
from controller.plant.parameters import default_parameters
from controller.plant.patient import (
    ResistingParameters,
    ResistingPatient,
    SpasticParameters,
    SpasticPatient,
)
from controller.settings import DEVICE_KNEE_MAX_RAD, DEVICE_KNEE_MIN_RAD

#: A spastic patient whose reflex stays within the orthosis' torque over the strokes it can reach
#: seated (threshold 34 deg/s, mild gain, mild tone about 57 deg).
SPASTIC = SpasticParameters(
    threshold_rad_per_s=0.6, gain_nm_s_per_rad=1.0, tone_stiffness_nm_per_rad=3.0, rest_angle_rad=1.0
)
#: A resisting patient soft enough that a 3 N m threshold leaves some range to measure.
RESISTING = ResistingParameters(intended_angle_rad=1.2, stiffness_nm_per_rad=10.0)


@dataclass(frozen=True, slots=True)
class Figure:
    name: str
    known: float
    measured: float | None
    unit: str

    @property
    def error(self) -> float | None:
        return None if self.measured is None else self.measured - self.known


def default_limits() -> AssessmentLimits:
    return AssessmentLimits(DEVICE_KNEE_MIN_RAD, DEVICE_KNEE_MAX_RAD, 10.0, 4.0)


def assess_twin(
    patient: SpasticParameters | ResistingParameters, kind: AssessmentKind, start_rad: float = 1.0
) -> dict[str, Any]:
    plant = default_parameters(3)
    simulated = (
        SpasticPatient(patient) if isinstance(patient, SpasticParameters) else ResistingPatient(patient)
    )
    dut = LockstepDut(orthosis=SimulatedOrthosis(plant, simulated, knee_angle_rad=start_rad))
    spec = AssessmentSpec(kind, LegGravity(plant.leg.gravity_stiffness_nm_per_rad))
    return run_assessment(dut, spec, default_limits())


def spastic_figures(result: dict[str, Any], p: SpasticParameters = SPASTIC) -> list[Figure]:
    vr, ps = result["velocity_resistance"], result["passive_stiffness"]
    stiffness = [s["stiffness_nm_per_rad"] for s in ps["segments"]]
    return [
        Figure("reflex threshold", p.threshold_rad_per_s, vr["threshold_rad_per_s"], "rad/s"),
        Figure("reflex gain", p.gain_nm_s_per_rad, vr["reflex_gain_nm_s_per_rad"], "N m s/rad"),
        Figure(
            "tone (mean passive stiffness)",
            p.tone_stiffness_nm_per_rad,
            sum(stiffness) / len(stiffness),
            "N m/rad",
        ),
    ]


def resisting_figures(result: dict[str, Any], p: ResistingParameters = RESISTING) -> list[Figure]:
    ps, rom = result["passive_stiffness"], result["range_of_motion"]
    stiffness = [s["stiffness_nm_per_rad"] for s in ps["segments"]]
    # Where the resistance (elastic plus viscous at the sweep's speed) reaches the threshold.
    viscous = p.damping_nm_s_per_rad * rom["speed_rad_per_s"]
    flexion = p.intended_angle_rad + (rom["resistance_threshold_nm"] - viscous) / p.stiffness_nm_per_rad
    return [
        Figure("stiffness", p.stiffness_nm_per_rad, sum(stiffness) / len(stiffness), "N m/rad"),
        Figure("flexion limit", flexion, rom["flexion_limit_rad"], "rad"),
    ]
