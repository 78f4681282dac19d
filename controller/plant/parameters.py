"""One parameter set for the simulated orthosis, used by every experiment.

Each value says where it comes from: a table of CEP 2015 (dos Santos, Caurin & Siqueira, Control
Engineering Practice 2015), Kong 2009 (IEEE/ASME Trans. Mechatronics 14(1)), a Maxon datasheet
(RE 40 150 W 24 V, order no. 148867; EPOS 24/5), or "calibrated": chosen inside its physical range
so that the simulated experiments give the paper's figures (docs/plant-calibration.md has the
figures measured against the paper's).

The values and their sources are data (plant_parameters.json beside this module, read and checked
once at import by controller.plant.parameter_data); the dataclasses check their ranges. The
orthosis description (controller.contract.orthosis) keeps the springs, gear, speed and encoders.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from controller.contract.orthosis import ORTHOSIS
from controller.errors import ConfigurationError
from controller.plant.parameter_data import ParameterData, load_parameter_data
from controller.settings import DEVICE_KNEE_MAX_RAD, DEVICE_KNEE_MIN_RAD

_TWO_PI = 2.0 * math.pi

#: The names each section of plant_parameters.json holds (every other field has its home elsewhere).
DATA_FIELDS: dict[str, frozenset[str]] = {
    "spring": frozenset({"backlash_rad"}),
    "drive": frozenset(
        {
            "inertia_worm_wheel_kg_m2",
            "damping_worm_wheel_nm_s_per_rad",
            "gear_efficiency",
            "coulomb_friction_motor_nm",
            "friction_smoothing_rad_per_s",
            "torque_constant_nm_per_a",
            "continuous_current_a",
            "peak_current_a",
            "velocity_kp_a_per_rad_s",
            "velocity_ki_a_per_rad",
            "velocity_filter_hz",
            "setpoint_delay_s",
        }
    ),
    "leg": frozenset(
        {
            "inertia_kg_m2",
            "mass_kg",
            "com_distance_m",
            "passive_damping_nm_s_per_rad",
            "hard_stop_stiffness_nm_per_rad",
            "hard_stop_damping_nm_s_per_rad",
            "gravity_m_per_s2",
        }
    ),
    "plant": frozenset({"physics_rate_hz"}),
}
#: The packaged parameter set, read and checked once.
PARAMETER_DATA: ParameterData = load_parameter_data(DATA_FIELDS)
_D = PARAMETER_DATA.value


@dataclass(frozen=True, slots=True)
class SpringParameters:
    """A custom torsion spring with the worm-gear backlash in series (CEP 2015 sec. 3.1, Table 2).

    Compression is positive deflection (worm wheel ahead of the knee in flexion), the stiffer side.
    """

    number: int
    stiffness_extension_nm_per_rad: float
    stiffness_compression_nm_per_rad: float
    backlash_rad: float = _D("spring", "backlash_rad")

    def __post_init__(self) -> None:
        for name in ("stiffness_extension_nm_per_rad", "stiffness_compression_nm_per_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 1.0 <= value <= 10_000.0):
                raise ConfigurationError(f"{name}={value}: must be finite, within [1, 10000] N m/rad")
        if not (math.isfinite(self.backlash_rad) and 0.0 <= self.backlash_rad <= 0.05):
            raise ConfigurationError(f"backlash_rad={self.backlash_rad}: must lie in [0, 0.05] rad")


#: CEP 2015 Table 2, measured with an ATI Gamma SI-65-5 (extension / compression, N m/rad).
SPRINGS: dict[int, SpringParameters] = {
    s.number: SpringParameters(s.number, s.stiffness_extension_nm_per_rad, s.stiffness_compression_nm_per_rad)
    for s in ORTHOSIS.springs
}


def spring_parameters(number: int) -> SpringParameters:
    """Spring 1, 2 or 3 of CEP 2015 Table 2."""
    try:
        return SPRINGS[number]
    except KeyError:
        raise ConfigurationError(f"spring={number}: must be 1, 2 or 3 (CEP 2015 Table 2)") from None


@dataclass(frozen=True, slots=True)
class DriveParameters:
    """Motor, worm gear, encoders and the EPOS 24/5 inner velocity loop."""

    gear_ratio: float = ORTHOSIS.gear_ratio  # CEP 2015 Table 3; HPC M1-150 worm gear
    # Sources in plant_parameters.json. B_eq is Table 3's 60 read as 60e-3 (the RE 40's no-load
    # friction); the worm-gear losses are the efficiency, as load-dependent Coulomb friction (the
    # motor supplies tau_l / (N eta)); the Coulomb friction at the motor is smoothed below
    # `friction_smoothing_rad_per_s` so the integration stays stable.
    inertia_worm_wheel_kg_m2: float = _D("drive", "inertia_worm_wheel_kg_m2")
    damping_worm_wheel_nm_s_per_rad: float = _D("drive", "damping_worm_wheel_nm_s_per_rad")
    gear_efficiency: float = _D("drive", "gear_efficiency")
    coulomb_friction_motor_nm: float = _D("drive", "coulomb_friction_motor_nm")
    friction_smoothing_rad_per_s: float = _D("drive", "friction_smoothing_rad_per_s")
    torque_constant_nm_per_a: float = _D("drive", "torque_constant_nm_per_a")
    continuous_current_a: float = _D("drive", "continuous_current_a")
    peak_current_a: float = _D("drive", "peak_current_a")
    max_motor_speed_rpm: float = ORTHOSIS.motor_max_speed_rpm  # RE 40 datasheet / CEP 2015 sec. 3
    # The EPOS 24/5 velocity PI (A per rad/s at the motor shaft) and its velocity filter, calibrated
    # against Fig. 14 (Table 3's k_p = 11.9, k_i = 1.19 as SI are a 2.7 kHz loop the EPOS cannot
    # have): a soft loop whose lag lets the published K(s) reach 7.7-8.6 Hz at 200 Hz.
    velocity_kp_a_per_rad_s: float = _D("drive", "velocity_kp_a_per_rad_s")
    velocity_ki_a_per_rad: float = _D("drive", "velocity_ki_a_per_rad")
    velocity_filter_hz: float = _D("drive", "velocity_filter_hz")
    # From the SYNC to the moment the velocity loop acts on a set-point, beyond the bus's one period.
    setpoint_delay_s: float = _D("drive", "setpoint_delay_s")
    motor_encoder_counts_per_rev: int = ORTHOSIS.motor_counts_per_rev  # magneto-resistive, quadrature
    output_encoder_counts_per_rev: int = ORTHOSIS.knee_counts_per_rev  # HEDS 5540, quadrature

    def __post_init__(self) -> None:
        positive = (
            "gear_ratio",
            "inertia_worm_wheel_kg_m2",
            "torque_constant_nm_per_a",
            "continuous_current_a",
            "peak_current_a",
            "max_motor_speed_rpm",
            "velocity_kp_a_per_rad_s",
            "velocity_filter_hz",
            "friction_smoothing_rad_per_s",
        )
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigurationError(f"{name}={value}: must be finite and > 0")
        non_negative = (
            "setpoint_delay_s",
            "damping_worm_wheel_nm_s_per_rad",
            "coulomb_friction_motor_nm",
            "velocity_ki_a_per_rad",
        )
        for name in non_negative:
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigurationError(f"{name}={value}: must be finite and >= 0")
        if not (math.isfinite(self.gear_efficiency) and 0.1 <= self.gear_efficiency <= 1.0):
            raise ConfigurationError(f"gear_efficiency={self.gear_efficiency}: must lie in [0.1, 1]")
        if self.setpoint_delay_s > 0.05:
            raise ConfigurationError(f"setpoint_delay_s={self.setpoint_delay_s}: must be at most 0.05 s")
        if self.peak_current_a < self.continuous_current_a:
            raise ConfigurationError(
                f"peak_current_a={self.peak_current_a} must be >= "
                f"continuous_current_a={self.continuous_current_a}"
            )
        for name in ("motor_encoder_counts_per_rev", "output_encoder_counts_per_rev"):
            value = getattr(self, name)
            if value < 4:
                raise ConfigurationError(f"{name}={value}: must be >= 4")

    @property
    def motor_inertia_kg_m2(self) -> float:
        """J_eq / N^2: the inertia the motor accelerates (CEP 2015 eq. 10 read at the motor)."""
        return self.inertia_worm_wheel_kg_m2 / (self.gear_ratio * self.gear_ratio)

    @property
    def motor_damping_nm_s_per_rad(self) -> float:
        """B_eq / N^2 at the motor shaft."""
        return self.damping_worm_wheel_nm_s_per_rad / (self.gear_ratio * self.gear_ratio)

    @property
    def max_motor_speed_rad_per_s(self) -> float:
        return self.max_motor_speed_rpm * _TWO_PI / 60.0


@dataclass(frozen=True, slots=True)
class LegParameters:
    """Shank and foot about the knee (Kong 2009 Table II, Winter's anthropometry) and the joint stops."""

    # Sources in plant_parameters.json: Kong 2009 Table II, Winter's anthropometry, Zhang et al. 1998.
    inertia_kg_m2: float = _D("leg", "inertia_kg_m2")
    mass_kg: float = _D("leg", "mass_kg")
    com_distance_m: float = _D("leg", "com_distance_m")
    passive_damping_nm_s_per_rad: float = _D("leg", "passive_damping_nm_s_per_rad")
    # Mechanism range of the orthosis (controller.settings DEVICE_KNEE_*), enforced as stiff stops.
    hard_stop_min_rad: float = DEVICE_KNEE_MIN_RAD
    hard_stop_max_rad: float = DEVICE_KNEE_MAX_RAD
    # The metal end stops: 30000 N m/rad with the shank is a 41 Hz contact mode (stable at the 500 Hz
    # slowest physics rate, omega h = 0.51), damped to half of critical; 3000 N m/rad let the knee
    # 0.06 rad past the device range (tests/controller/plant/test_hard_stops_hold_every_patient.py).
    hard_stop_stiffness_nm_per_rad: float = _D("leg", "hard_stop_stiffness_nm_per_rad")
    hard_stop_damping_nm_s_per_rad: float = _D("leg", "hard_stop_damping_nm_s_per_rad")
    gravity_m_per_s2: float = _D("leg", "gravity_m_per_s2")

    def __post_init__(self) -> None:
        for name in ("inertia_kg_m2", "hard_stop_stiffness_nm_per_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigurationError(f"{name}={value}: must be finite and > 0")
        for name in (
            "mass_kg",
            "com_distance_m",
            "passive_damping_nm_s_per_rad",
            "hard_stop_damping_nm_s_per_rad",
            "gravity_m_per_s2",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigurationError(f"{name}={value}: must be finite and >= 0")
        if not (math.isfinite(self.hard_stop_min_rad) and math.isfinite(self.hard_stop_max_rad)):
            raise ConfigurationError("hard stops must be finite")
        if self.hard_stop_min_rad >= self.hard_stop_max_rad:
            raise ConfigurationError(
                f"hard_stop_min_rad={self.hard_stop_min_rad} must be below "
                f"hard_stop_max_rad={self.hard_stop_max_rad}"
            )

    @property
    def gravity_stiffness_nm_per_rad(self) -> float:
        """m g l: the gravity torque per radian near the hanging position (Kong 2009 eq. 5)."""
        return self.mass_kg * self.gravity_m_per_s2 * self.com_distance_m


@dataclass(frozen=True, slots=True)
class PlantParameters:
    """Everything the simulated orthosis needs: spring, drive, leg, physics step."""

    spring: SpringParameters = field(default_factory=lambda: SPRINGS[3])
    drive: DriveParameters = field(default_factory=DriveParameters)
    leg: LegParameters = field(default_factory=LegParameters)
    # The EPOS 24/5 velocity-loop rate, 12x above the model's fastest mode (the hard-stop contact):
    # semi-implicit Euler is stable there.
    physics_rate_hz: float = _D("plant", "physics_rate_hz")

    def __post_init__(self) -> None:
        if not (math.isfinite(self.physics_rate_hz) and 500.0 <= self.physics_rate_hz <= 50_000.0):
            raise ConfigurationError(f"physics_rate_hz={self.physics_rate_hz}: must lie in [500, 50000] Hz")

    def with_spring(self, number: int) -> PlantParameters:
        """The same parameter set with spring 1, 2 or 3 fitted."""
        return replace(self, spring=spring_parameters(number))


def default_parameters(spring_number: int = 3) -> PlantParameters:
    """The calibrated parameter set with spring 1, 2 or 3."""
    return PlantParameters(spring=spring_parameters(spring_number))


def _check_data_fields() -> None:
    """Every name of the data file is a field of its dataclass (a renamed field fails at import)."""
    owners = {
        "spring": SpringParameters,
        "drive": DriveParameters,
        "leg": LegParameters,
        "plant": PlantParameters,
    }
    for section, names in DATA_FIELDS.items():
        unknown = names - {f.name for f in fields(owners[section])}
        if unknown:
            raise ConfigurationError(f"plant_parameters.json: {section}: no such field(s) {sorted(unknown)}")


_check_data_fields()


def parameters_from_file(path: Path, spring_number: int = 3) -> PlantParameters:
    """A parameter set from a file in the format of plant_parameters.json (a fit's result, say),
    checked as the packaged one is: every name present, a known source, each value in its range."""
    data = load_parameter_data(DATA_FIELDS, path)
    values: dict[str, dict[str, Any]] = {section: dict(data.values(section)) for section in DATA_FIELDS}
    return PlantParameters(
        spring=replace(spring_parameters(spring_number), **values["spring"]),
        drive=DriveParameters(**values["drive"]),
        leg=LegParameters(**values["leg"]),
        **values["plant"],
    )
