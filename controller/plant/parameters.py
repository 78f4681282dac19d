"""One parameter set for the simulated orthosis, used by every experiment.

Each value says where it comes from: a table of CEP 2015 (dos Santos, Caurin & Siqueira, Control
Engineering Practice 2015), Kong 2009 (IEEE/ASME Trans. Mechatronics 14(1)), a Maxon datasheet
(RE 40 150 W 24 V, order no. 148867; EPOS 24/5), or "calibrated": chosen inside its physical range
so that the simulated experiments give the paper's figures (docs/plant-calibration.md has the
figures measured against the paper's).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from controller.contract.orthosis import ORTHOSIS
from controller.errors import ConfigurationError
from controller.settings import DEVICE_KNEE_MAX_RAD, DEVICE_KNEE_MIN_RAD

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True, slots=True)
class SpringParameters:
    """A custom torsion spring with the worm-gear backlash in series (CEP 2015 sec. 3.1, Table 2).

    Compression is positive deflection (worm wheel ahead of the knee in flexion), the stiffer side.
    """

    number: int
    stiffness_extension_nm_per_rad: float
    stiffness_compression_nm_per_rad: float
    backlash_rad: float = 0.0044  # CEP 2015 sec. 3.1: backlash of the worm gear, +-0.0044 rad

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
    # CEP 2015 Table 3: J_eq = J_ww + J_s + (J_m + J_wg) N^2 = 0.47 kg m^2 at the worm wheel, i.e.
    # 2.09e-5 kg m^2 at the motor shaft: the RE 40 rotor (datasheet 142 g cm^2) plus ~0.67e-5 for
    # the worm. Physically consistent, so it is used as printed.
    inertia_worm_wheel_kg_m2: float = 0.47
    # CEP 2015 Table 3 prints B_eq = 60 N m s/rad. At the worm wheel that would need 2.3 N m of
    # motor torque at 8200 rpm (12x the RE 40's continuous torque): the drive could never reach the
    # paper's +-55 rpm output. Read as 60e-3 N m s/rad it matches the RE 40 no-load friction
    # (datasheet: 69 mA x 30.2 mN m/A at 7580 rpm = 2.6e-6 N m s/rad at the motor, x N^2 = 0.059),
    # so that is the viscous term used here; the worm-gear losses are modelled as efficiency below.
    damping_worm_wheel_nm_s_per_rad: float = 0.06
    # Worm-gear losses as load-dependent Coulomb friction: the motor supplies tau_l / (N eta).
    # CEP 2015 sec. 3 sizes the gear with a 1.8 safety factor for these losses: eta = 1/1.8.
    gear_efficiency: float = 0.55
    # Brush and bearing Coulomb friction at the motor: RE 40 datasheet no-load current 69 mA x k_t
    # (2.1 mN m), smoothed below `friction_smoothing_rad_per_s` so the integration stays stable.
    coulomb_friction_motor_nm: float = 0.0021
    friction_smoothing_rad_per_s: float = 2.0
    # RE 40 148867 datasheet: 30.2 mN m/A (CEP 2015 Table 3 prints 0.03 "A/N m": the same number).
    torque_constant_nm_per_a: float = 0.0302
    # RE 40 max continuous torque 0.181 N m (CEP 2015 sec. 3) = 6.0 A; the EPOS 24/5 delivers 5 A
    # continuous and 10 A peak (datasheet). The peak is the EPOS output current limit (2x the
    # continuous, Maxon's default for the motor data).
    continuous_current_a: float = 5.0
    peak_current_a: float = 10.0
    max_motor_speed_rpm: float = ORTHOSIS.motor_max_speed_rpm  # RE 40 datasheet / CEP 2015 sec. 3
    # EPOS 24/5 velocity loop (CEP 2015 sec. 4.1: PI auto-tuned by the EPOS set-up). Table 3 prints
    # k_p = 11.9, k_i = 1.19 in the model's units; taken as SI (k_t k_p / J = 17000 rad/s) they give
    # a 2.7 kHz loop, beyond the EPOS 1 kHz velocity sampling, and a current demand of 12 A per
    # 10 rpm of error. Calibrated instead (A per rad/s at the motor shaft) so that the chirp
    # bandwidths of CEP 2015 Fig. 14 come out (docs/plant-calibration.md): k_t k_p / J = 36 rad/s and
    # sqrt(k_t k_i / J) = 47 rad/s, a soft loop (about 6-7 Hz) with the reflected 0.47 kg m^2.
    # The inner loop's lag is what lets the published K(s) reach 7.6-8.6 Hz at 200 Hz.
    velocity_kp_a_per_rad_s: float = 0.025
    velocity_ki_a_per_rad: float = 1.5
    # EPOS "velocity actual value averaged": a first-order low-pass of the encoder velocity
    # (calibrated together with the PI; 40-80 Hz give the same figures within 2 %).
    velocity_filter_hz: float = 60.0
    # Time from the SYNC at which a velocity set-point is applied to the moment the EPOS velocity
    # loop acts on it (RPDO processing in the drive), on top of the one-period SYNC/PDO delay that
    # the bus itself gives. Calibrated (docs/plant-calibration.md).
    setpoint_delay_s: float = 0.0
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

    # Kong 2009 Table II: foot + shank, 50th percentile male 0.660, female 0.459 kg m^2 (about the knee).
    inertia_kg_m2: float = 0.459
    # Winter: foot + leg 0.061 of body mass (70 kg: 4.27 kg), centre of mass 0.606 of the 0.43 m
    # knee-malleolus length from the knee; m g l = 10.9 N m/rad.
    mass_kg: float = 4.27
    com_distance_m: float = 0.26
    # Passive joint damping of a relaxed knee (Zhang et al. 1998, cited in CEP 2015 sec. 4.4: about
    # 0.1-1 N m s/rad); 0.5 is mid-range.
    passive_damping_nm_s_per_rad: float = 0.5
    # Mechanism range of the orthosis (controller.settings DEVICE_KNEE_*), enforced as stiff stops.
    hard_stop_min_rad: float = DEVICE_KNEE_MIN_RAD
    hard_stop_max_rad: float = DEVICE_KNEE_MAX_RAD
    # The orthosis' metal end stops: 30000 N m/rad with the shank is a 41 Hz contact mode (stable at
    # the 500 Hz slowest physics rate, omega h = 0.51), damped to half of critical so it does not
    # bounce. Stiff enough that the knee stays within the device range plus the supervisor's 0.02 rad
    # margin when it hits a stop at the device speed limit (5.7 rad/s) under the strongest push a
    # patient model accepts plus the spring at its trip level
    # (tests/controller/plant/test_hard_stops_hold_every_patient.py); 3000 N m/rad let it 0.06 rad past.
    hard_stop_stiffness_nm_per_rad: float = 30000.0
    hard_stop_damping_nm_s_per_rad: float = 117.0
    gravity_m_per_s2: float = 9.81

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
    # 1 kHz: the EPOS 24/5 velocity-loop sampling rate (datasheet), and 12x above the fastest mode
    # of the model (the 81 rad/s hard-stop contact); semi-implicit Euler is stable there.
    physics_rate_hz: float = 1000.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.physics_rate_hz) and 500.0 <= self.physics_rate_hz <= 50_000.0):
            raise ConfigurationError(f"physics_rate_hz={self.physics_rate_hz}: must lie in [500, 50000] Hz")

    def with_spring(self, number: int) -> PlantParameters:
        """The same parameter set with spring 1, 2 or 3 fitted."""
        return replace(self, spring=spring_parameters(number))


def default_parameters(spring_number: int = 3) -> PlantParameters:
    """The calibrated parameter set with spring 1, 2 or 3."""
    return PlantParameters(spring=spring_parameters(spring_number))
