"""What an assessment is asked to do, checked before anything moves.

The three assessments build on each other: the passive stiffness is measured over the range of
motion just found, and the velocity-dependent resistance runs its strokes over that range and
subtracts the passive stiffness. Asking for one runs the ones it needs first.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from controller import commands
from controller.assess.gravity import LegGravity
from controller.contract.enums import AssessmentKind
from controller.errors import CommandRejected, ConfigurationError

DEG = math.pi / 180.0
#: Orthosis torque at which a sweep ends by default (lowered to the patient's limit when below).
DEFAULT_TORQUE_CAP_NM = 8.0


#: Each assessment with the ones it needs, in the order they run.
_NEEDS: dict[AssessmentKind, tuple[AssessmentKind, ...]] = {
    AssessmentKind.RANGE_OF_MOTION: (AssessmentKind.RANGE_OF_MOTION,),
    AssessmentKind.PASSIVE_STIFFNESS: (AssessmentKind.RANGE_OF_MOTION, AssessmentKind.PASSIVE_STIFFNESS),
    AssessmentKind.VELOCITY_RESISTANCE: tuple(AssessmentKind),
}


def steps_for(kind: AssessmentKind) -> tuple[AssessmentKind, ...]:
    return _NEEDS[kind]


@dataclass(frozen=True, slots=True)
class AssessmentLimits:
    """What the procedure may do to this patient: the supervisor's limits at the start."""

    knee_min_rad: float
    knee_max_rad: float
    torque_limit_nm: float
    knee_speed_limit_rad_per_s: float
    #: Kept between the knee and the allowed range, so the supervisor's range taper never acts.
    range_margin_rad: float = 0.08

    def __post_init__(self) -> None:
        if not self.knee_max_rad - self.knee_min_rad > 2.0 * self.range_margin_rad + 0.1:
            raise ConfigurationError(
                f"knee range [{self.knee_min_rad}, {self.knee_max_rad}] rad: too narrow to assess"
            )

    @property
    def low_rad(self) -> float:
        return self.knee_min_rad + self.range_margin_rad

    @property
    def high_rad(self) -> float:
        return self.knee_max_rad - self.range_margin_rad


@dataclass(frozen=True, slots=True)
class AssessmentSpec:
    """The protocol. Defaults: 10 deg/s for the passive sweeps (well below the stretch reflex of a
    spastic muscle, which clinical protocols keep under 10-20 deg/s), a 3 N m resistance to end the
    range of motion, 30, 90 and 150 deg/s strokes (the Tardieu scale's V1 "as slow as possible",
    V2 "the speed of gravity" and V3 "as fast as possible", the last capped by what the device's
    torque can accelerate the shank to over a knee's range)."""

    kind: AssessmentKind
    gravity: LegGravity
    slow_speed_rad_per_s: float = 10.0 * DEG
    rom_resistance_nm: float = 3.0
    #: Orthosis torque at which a sweep ends whatever the resistance (at most the patient's limit).
    torque_cap_nm: float = DEFAULT_TORQUE_CAP_NM
    speeds_rad_per_s: tuple[float, ...] = (30.0 * DEG, 90.0 * DEG, 150.0 * DEG)
    acceleration_rad_per_s2: float = 12.0
    stiffness_cycles: int = 1
    segments: int = 3

    def __post_init__(self) -> None:
        def check(name: str, value: float, low: float, high: float) -> None:
            if not (math.isfinite(value) and low <= value <= high):
                raise ConfigurationError(f"{name}={value}: must be finite, within [{low}, {high}]")

        check("slow_speed_rad_per_s", self.slow_speed_rad_per_s, 1.0 * DEG, 20.0 * DEG)
        check("rom_resistance_nm", self.rom_resistance_nm, 0.5, 15.0)
        check("torque_cap_nm", self.torque_cap_nm, 1.0, 15.0)
        if not 3 <= len(self.speeds_rad_per_s) <= 6:
            raise ConfigurationError("speeds_rad_per_s: 3 to 6 speeds are required")
        for v in self.speeds_rad_per_s:
            check("speeds_rad_per_s", v, 10.0 * DEG, 330.0 * DEG)
        if list(self.speeds_rad_per_s) != sorted(set(self.speeds_rad_per_s)):
            raise ConfigurationError("speeds_rad_per_s: distinct, in increasing order")
        check("acceleration_rad_per_s2", self.acceleration_rad_per_s2, 1.0, 40.0)
        check("stiffness_cycles", self.stiffness_cycles, 1, 5)
        check("segments", self.segments, 1, 6)

    def within(self, limits: AssessmentLimits) -> None:
        """Refuse (never clamp) a protocol the patient's limits do not allow."""
        if self.torque_cap_nm > limits.torque_limit_nm:
            raise CommandRejected(
                f"torque_cap_nm={self.torque_cap_nm}: above the patient's torque limit "
                f"{limits.torque_limit_nm} N m",
                field="torque_cap_nm",
            )
        if self.rom_resistance_nm >= self.torque_cap_nm:
            raise CommandRejected(
                f"rom_resistance_nm={self.rom_resistance_nm}: must be below "
                f"torque_cap_nm={self.torque_cap_nm}",
                field="rom_resistance_nm",
            )
        fastest = self.speeds_rad_per_s[-1]
        if fastest > limits.knee_speed_limit_rad_per_s:
            raise CommandRejected(
                f"speeds_deg_per_s: {fastest / DEG:.0f} deg/s is above the knee speed limit "
                f"{limits.knee_speed_limit_rad_per_s / DEG:.0f} deg/s",
                field="speeds_deg_per_s",
            )


def parse_request(args: Mapping[str, Any], limits: AssessmentLimits) -> AssessmentSpec:
    """ASSESS {kind, body_mass_kg, shank_length_m, ...}: each value range-checked, then the whole
    protocol checked against the patient's limits."""
    kind = commands.enum_value(args, "kind", AssessmentKind)
    body = commands.number(args, "body_mass_kg", low=20.0, high=250.0, unit="kg")
    shank = commands.number(args, "shank_length_m", low=0.1, high=0.7, unit="m")
    kwargs: dict[str, Any] = {"kind": kind, "gravity": LegGravity.from_anthropometry(body, shank)}
    slow = commands.optional_number(args, "slow_speed_deg_per_s", low=1.0, high=20.0, unit="deg/s")
    if slow is not None:
        kwargs["slow_speed_rad_per_s"] = slow * DEG
    for name, low, high, unit in (
        ("rom_resistance_nm", 0.5, 15.0, "N m"),
        ("torque_cap_nm", 1.0, 15.0, "N m"),
        ("acceleration_rad_per_s2", 1.0, 40.0, "rad/s^2"),
    ):
        value = commands.optional_number(args, name, low=low, high=high, unit=unit)
        if value is not None:
            kwargs[name] = value
    speeds = args.get("speeds_deg_per_s")
    if speeds is not None:
        if not isinstance(speeds, list | tuple) or not 3 <= len(speeds) <= 6:
            raise CommandRejected(
                "speeds_deg_per_s: a list of 3 to 6 speeds is required", field="speeds_deg_per_s"
            )
        kwargs["speeds_rad_per_s"] = tuple(
            commands.number({"v": v}, "v", low=10.0, high=330.0, unit="deg/s") * DEG for v in speeds
        )
    if "torque_cap_nm" not in kwargs:
        # A fifth below the patient's limit: braking at the cap overshoots it by a little.
        kwargs["torque_cap_nm"] = min(DEFAULT_TORQUE_CAP_NM, 0.8 * limits.torque_limit_nm)
    try:
        spec = AssessmentSpec(**kwargs)
    except ConfigurationError as exc:
        raise CommandRejected(str(exc), field="kind") from exc
    spec.within(limits)
    return spec
