"""The limits of every setting a clinician or an engineer sends: one definition for both processes.

The backend's request models take their bounds from here (and so the OpenAPI schema, and through
it the console's fields); the controller re-checks every command against the same values. Why
each value is what it is: docs/architecture.md, "The contract".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.contract.errors import CommandRejected, ConfigurationError
from controller.contract.orthosis import ORTHOSIS, OrthosisDescription


@dataclass(frozen=True, slots=True)
class Limit:
    """[low, high] in `unit`; with `low_exclusive`, (low, high]."""

    low: float
    high: float
    unit: str
    low_exclusive: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low < self.high):
            raise ConfigurationError(
                f"Limit [{self.low}, {self.high}] {self.unit}: must be finite, low < high"
            )

    def holds(self, value: float) -> bool:
        above = value > self.low if self.low_exclusive else value >= self.low
        return math.isfinite(value) and above and value <= self.high

    def check(self, name: str, value: float) -> float:
        """`value`, or CommandRejected naming `name` and the limit (never clamped)."""
        if not self.holds(value):
            opening = "(" if self.low_exclusive else "["
            raise CommandRejected(
                f"{name}={value}: must be finite, within {opening}{self.low:g}, {self.high:g}] {self.unit}",
                field=name,
            )
        return value


@dataclass(frozen=True, slots=True)
class SettingLimits:
    """Every setting's limit. Built from an orthosis description (`setting_limits`)."""

    #: A patient's torque limit: at most what the orthosis is built for (CEP 2015 sec. 3).
    torque_limit_nm: Limit
    #: A patient's knee range, and an equilibrium angle: the mechanism's range.
    knee_angle_rad: Limit
    #: A patient's knee speed limit: the gear's output speed at the motor's maximum.
    knee_speed_limit_rad_per_s: Limit
    #: Rendered stiffness k_v of a schedule phase or a live change. Above the springs' 84-105 N m/rad
    #: the rendering is limited by the spring, and the stiffness-control bandwidth is already 2.5-3.8
    #: Hz at 60 N m/rad (CEP 2015 Table 5); the paper walks at 100 (sec. 5.2): 150 is the cap.
    stiffness_nm_per_rad: Limit
    #: Rendered damping b_v: the range characterised in CEP 2015 Fig. 16 (5, 10, 15 N m s/rad).
    damping_nm_s_per_rad: Limit
    #: Blend between schedule phases: at least one 50 Hz torque-filter period, at most a second
    #: (about a whole gait cycle of normal walking, so a blend never spans more than one cycle).
    transition_s: Limit
    #: Phases of a stiffness schedule: the seven of Perry 1992 split about twice over.
    schedule_phases_max: int
    #: Frequency of a torque-tracking signal (sine, chirp): the paper's chirps reach 20 Hz (Fig. 14).
    torque_signal_frequency_hz: Limit
    #: Amplitude of a torque signal or a characterization chirp: the design torque.
    torque_amplitude_nm: Limit
    #: Damping (N m s/rad) or stiffness (N m/rad) under test in a characterization run: the impedance
    #: law's gain, allowed above the schedule's caps to measure where the rendering fails.
    characterization_gain: Limit


def setting_limits(orthosis: OrthosisDescription) -> SettingLimits:
    return SettingLimits(
        torque_limit_nm=Limit(0.0, orthosis.design_torque_nm, "N m", low_exclusive=True),
        knee_angle_rad=Limit(orthosis.knee_min_rad, orthosis.knee_max_rad, "rad"),
        knee_speed_limit_rad_per_s=Limit(
            0.0, orthosis.knee_speed_limit_rad_per_s, "rad/s", low_exclusive=True
        ),
        stiffness_nm_per_rad=Limit(0.0, 150.0, "N m/rad"),
        damping_nm_s_per_rad=Limit(0.0, 15.0, "N m s/rad"),
        transition_s=Limit(0.02, 1.0, "s"),
        schedule_phases_max=16,
        torque_signal_frequency_hz=Limit(0.0, 50.0, "Hz"),
        torque_amplitude_nm=Limit(0.0, orthosis.design_torque_nm, "N m"),
        characterization_gain=Limit(0.0, 200.0, "", low_exclusive=True),
    )


#: The limits of the orthosis of CEP 2015, loaded once.
LIMITS = setting_limits(ORTHOSIS)
