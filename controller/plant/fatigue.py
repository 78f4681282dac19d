"""Fatigue: a simulated patient whose muscle torque fades with the time since it was chosen,
strength = floor + (1 - floor) exp(-t / time_constant) times what the patient would do fresh.

The fatiguing patient (PatientBehaviour.FATIGUING, plant/patient.py) is the treadmill walker who
tires: the assist-as-needed tests walk it beside the fresh walker, the one needing less support as
it follows, the other more as it tires. Any other model can be tired the same way (a resisting
patient who lets go, tests/controller/plant/test_orthosis.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from controller.errors import ConfigurationError
from controller.modes import PatientBehaviour

if TYPE_CHECKING:  # patient.py builds the fatiguing walker from this module
    from controller.plant.patient import Patient


@dataclass(frozen=True, slots=True)
class FatigueParameters:
    """A tiring walker loses most of its strength over some minutes: 60 s by default (a fatigue
    shown within one short test), to a tenth of it."""

    time_constant_s: float = 60.0
    floor_fraction: float = 0.1

    def __post_init__(self) -> None:
        for name, value, low, high in (
            ("time_constant_s", self.time_constant_s, 1.0, 7200.0),
            ("floor_fraction", self.floor_fraction, 0.0, 1.0),
        ):
            if not (math.isfinite(value) and low <= value <= high):
                raise ConfigurationError(f"{name}={value}: must be finite, within [{low}, {high}]")


class FatiguedPatient:
    """`patient` at a strength that fades with its own time (`torque_nm`'s t, from its selection)."""

    behaviour = PatientBehaviour.FATIGUING

    def __init__(self, patient: Patient, fatigue: FatigueParameters | None = None) -> None:
        self.patient = patient
        self.fatigue = fatigue or FatigueParameters()

    @property
    def constrains_leg(self) -> bool:
        return self.patient.constrains_leg

    def strength_fraction(self, t_s: float) -> float:
        f = self.fatigue
        return f.floor_fraction + (1.0 - f.floor_fraction) * math.exp(-max(t_s, 0.0) / f.time_constant_s)

    def torque_nm(self, t_s: float, knee_angle_rad: float, knee_velocity_rad_per_s: float) -> float:
        fresh = self.patient.torque_nm(t_s, knee_angle_rad, knee_velocity_rad_per_s)
        return self.strength_fraction(t_s) * fresh

    def gait_progress(self, t_s: float) -> float | None:
        return self.patient.gait_progress(t_s)
