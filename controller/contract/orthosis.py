"""One validated description of the orthosis: encoders, gear, motor, springs, range, design torque.

The facts of CEP 2015 sec. 3 and Table 2. The drive layer, the sensing, the safety limits, the
simulator and the backend's validators take them from here, so a different build changes one
place, and a value no orthosis can have is refused at import with the field named.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.contract.errors import ConfigurationError


@dataclass(frozen=True, slots=True)
class SpringDescription:
    """One custom torsion spring (CEP 2015 Table 2); stiffnesses in N m/rad."""

    number: int
    thickness_m: float
    mass_kg: float
    stiffness_fem_nm_per_rad: float
    stiffness_extension_nm_per_rad: float  # negative deflection
    stiffness_compression_nm_per_rad: float  # positive deflection (the stiffer side, CEP 2015 sec. 3.1)
    stiffness_model_nm_per_rad: float  # value used in the model and the H-infinity design

    def __post_init__(self) -> None:
        for name in (
            "stiffness_fem_nm_per_rad",
            "stiffness_extension_nm_per_rad",
            "stiffness_compression_nm_per_rad",
            "stiffness_model_nm_per_rad",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and 1.0 <= value <= 10_000.0):
                raise ConfigurationError(f"SpringDescription.{name}={value}: must lie in [1, 10000] N m/rad")


#: CEP 2015 Table 2, measured with an ATI Gamma SI-65-5 (extension / compression) beside the FEM value.
CEP2015_SPRINGS = (
    SpringDescription(1, 0.006, 0.292, 150.0, 82.0, 85.0, 84.0),
    SpringDescription(2, 0.007, 0.338, 175.0, 92.0, 96.0, 94.0),
    SpringDescription(3, 0.008, 0.384, 200.0, 103.0, 106.0, 105.0),
)


@dataclass(frozen=True, slots=True)
class OrthosisDescription:
    #: Motor encoder after quadrature decoding: 1024-line magneto-resistive encoder, x4.
    motor_counts_per_rev: int = 4096
    #: Knee (output) encoder after quadrature decoding: HEDS 5540, 500 lines, x4.
    knee_counts_per_rev: int = 2000
    #: Worm gear N (HPC M1-150).
    gear_ratio: float = 150.0
    #: Maxon RE 40 maximum speed.
    motor_max_speed_rpm: float = 8200.0
    #: Assistance torque the orthosis is built for: 60 % of the knee peak of a 70 kg adult.
    design_torque_nm: float = 15.0
    #: Knee range of the mechanism, rad (full extension 0, flexion positive).
    knee_min_rad: float = -0.09
    knee_max_rad: float = 2.0
    #: Output speed of the worm gear at the motor's maximum: 8200 / 150 = 54.7 rpm = 5.72 rad/s.
    knee_speed_limit_rad_per_s: float = 5.7
    springs: tuple[SpringDescription, ...] = CEP2015_SPRINGS

    @property
    def motor_max_speed_rad_per_s(self) -> float:
        return self.motor_max_speed_rpm * 2.0 * math.pi / 60.0

    def __post_init__(self) -> None:
        for name in ("motor_counts_per_rev", "knee_counts_per_rev"):
            value = getattr(self, name)
            whole = isinstance(value, int) and not isinstance(value, bool)
            if not whole or not 4 <= value <= 1 << 24 or value % 4:
                raise ConfigurationError(
                    f"OrthosisDescription.{name}={value!r}: must be a whole multiple of 4 "
                    "(quadrature counts) in [4, 2^24]"
                )
        for name, low, high, unit in (
            ("gear_ratio", 1.0, 1000.0, ""),
            ("motor_max_speed_rpm", 100.0, 100_000.0, " rpm"),
            ("design_torque_nm", 0.1, 500.0, " N m"),
            ("knee_speed_limit_rad_per_s", 0.1, 50.0, " rad/s"),
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and low <= value <= high):
                raise ConfigurationError(
                    f"OrthosisDescription.{name}={value}: must lie in [{low:g}, {high:g}]{unit}"
                )
        if not (math.isfinite(self.knee_min_rad) and math.isfinite(self.knee_max_rad)) or not (
            -math.pi < self.knee_min_rad < self.knee_max_rad < math.pi
        ):
            raise ConfigurationError(
                f"OrthosisDescription.knee_min_rad/knee_max_rad=[{self.knee_min_rad}, {self.knee_max_rad}]: "
                "must be an increasing range inside (-pi, pi) rad"
            )
        fastest = self.motor_max_speed_rpm / self.gear_ratio * 2.0 * math.pi / 60.0
        if self.knee_speed_limit_rad_per_s > fastest:
            raise ConfigurationError(
                f"OrthosisDescription.knee_speed_limit_rad_per_s={self.knee_speed_limit_rad_per_s}: "
                f"above the gear's {fastest:.2f} rad/s at the motor's maximum speed"
            )
        numbers = [s.number for s in self.springs]
        if not numbers or numbers != list(range(1, len(numbers) + 1)):
            raise ConfigurationError(f"OrthosisDescription.springs: numbered {numbers}, must be 1, 2, ...")

    @property
    def motor_rad_per_count(self) -> float:
        return 2.0 * math.pi / self.motor_counts_per_rev

    @property
    def knee_rad_per_count(self) -> float:
        return 2.0 * math.pi / self.knee_counts_per_rev

    def spring(self, number: int) -> SpringDescription:
        """Spring `number` (CEP 2015 Table 2: 1, 2 or 3)."""
        for found in self.springs:
            if found.number == number:
                return found
        allowed = ", ".join(str(s.number) for s in self.springs)
        raise ConfigurationError(f"spring={number}: must be one of {allowed} (CEP 2015 Table 2)")


#: The orthosis of CEP 2015.
ORTHOSIS = OrthosisDescription()
