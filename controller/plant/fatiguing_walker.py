"""A walker who tires: the treadmill walker (patient.py WalkerPatient) whose effort fades as the
fatiguing patient's strength does, floor + (1 - floor) exp(-t / time_constant). The assist-as-needed
tests walk it next to the fresh walker: the one needs less support as it follows, the other more
as it tires."""

from __future__ import annotations

import math

from controller.modes import PatientBehaviour
from controller.plant.patient import WalkerParameters, WalkerPatient


class FatiguingWalkerPatient:
    behaviour = PatientBehaviour.WALKER

    def __init__(
        self,
        params: WalkerParameters | None = None,
        *,
        time_constant_s: float = 60.0,
        floor_fraction: float = 0.1,
    ) -> None:
        self.walker = WalkerPatient(params)
        self.time_constant_s = time_constant_s
        self.floor_fraction = floor_fraction

    @property
    def constrains_leg(self) -> bool:
        return False

    def strength_fraction(self, t_s: float) -> float:
        f = self.floor_fraction
        return f + (1.0 - f) * math.exp(-max(t_s, 0.0) / self.time_constant_s)

    def torque_nm(self, t_s: float, knee_angle_rad: float, knee_velocity_rad_per_s: float) -> float:
        return self.strength_fraction(t_s) * self.walker.torque_nm(
            t_s, knee_angle_rad, knee_velocity_rad_per_s
        )

    def gait_progress(self, t_s: float) -> float | None:
        return self.walker.gait_progress(t_s)
