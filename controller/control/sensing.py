"""Per-tick torque and knee-state estimate from the drive's encoders (CEP 2015 sec. 3.1, 4.1).

The drive layer hands over the encoder angles in rad (controller/control/drive_units.py, with the
resolutions of controller/contract/orthosis.py); the calibration's offsets are encoder counts (as the
calibration found them) and are turned into angles by the same conversion.
theta_m = motor angle - motor offset, theta_ww = theta_m / N + output offset angle,
theta_l = knee encoder angle; deflection = theta_ww - theta_l (the calibration's pair of
offsets only says where the spring is unloaded: the knee angle keeps the output encoder's own zero,
the knee at power-up, wherever the knee was when the backlash was centred); the worm-gear backlash
(± 0.0044 rad) is compensated by two lines from the origin to the regression lines at ± 0.01 rad
of deflection (CEP 2015 sec. 3.1, Fig. 7d);
tau_l = k_s x compensated deflection, with k_s for compression (positive deflection, the stiffer side)
or extension (negative deflection) from Table 2; then a 2nd-order 50 Hz Butterworth low-pass.

Sign conventions (Genu): both encoders count up when the knee flexes; positive deflection means the
worm wheel leads the knee in flexion, so positive torque flexes the knee.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mypy_extensions import mypyc_attr

from controller.control.drive_units import UNITS, DriveMeasurement, DriveUnits
from controller.control.filters import Biquad
from controller.control.published import (
    BACKLASH_BLEND_DEFLECTION_RAD,
    BACKLASH_RAD,
    GEAR_RATIO,
    TORQUE_FILTER_CUTOFF_HZ,
    spring,
)
from controller.errors import CalibrationError, ConfigurationError
from controller.records import builder


@dataclass(frozen=True, slots=True)
class SpringCalibration:
    """What the spring and backlash calibration found (or the published values of CEP 2015 Table 2).

    `motor_offset_counts` is the motor position that puts the worm wheel at the centre of the
    backlash with the spring unloaded and the knee at `output_offset_counts` (CEP 2015 sec. 3.1
    start-up centring).
    """

    stiffness_extension_nm_per_rad: float
    stiffness_compression_nm_per_rad: float
    backlash_rad: float = BACKLASH_RAD
    motor_offset_counts: int = 0
    output_offset_counts: int = 0
    blend_deflection_rad: float = BACKLASH_BLEND_DEFLECTION_RAD

    def __post_init__(self) -> None:
        for name in ("stiffness_extension_nm_per_rad", "stiffness_compression_nm_per_rad"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 1.0 <= v <= 10_000.0):
                raise CalibrationError(f"{name}={v}: must be finite, within [1, 10000] N m/rad")
        if not (math.isfinite(self.backlash_rad) and 0.0 <= self.backlash_rad < self.blend_deflection_rad):
            raise CalibrationError(
                f"backlash_rad={self.backlash_rad}: must be finite, >= 0 and below "
                f"blend_deflection_rad={self.blend_deflection_rad}"
            )
        if not (math.isfinite(self.blend_deflection_rad) and 0.0 < self.blend_deflection_rad <= 0.1):
            raise CalibrationError(
                f"blend_deflection_rad={self.blend_deflection_rad}: must lie in (0, 0.1] rad"
            )

    @classmethod
    def published(cls, spring_number: int, motor_offset_counts: int = 0) -> SpringCalibration:
        """CEP 2015 Table 2 extension / compression stiffness of spring 1, 2 or 3."""
        s = spring(spring_number)
        return cls(
            stiffness_extension_nm_per_rad=s.stiffness_extension_nm_per_rad,
            stiffness_compression_nm_per_rad=s.stiffness_compression_nm_per_rad,
            motor_offset_counts=motor_offset_counts,
        )

    def compensated_deflection_rad(self, deflection_rad: float) -> float:
        """Backlash compensation of CEP 2015 sec. 3.1.

        Beyond the blend point the regression line tau = k (d -+ backlash) holds; inside it a line
        through the origin meets the regression line at ± blend_deflection_rad, so low torques are
        still estimated and the characteristic is continuous.
        """
        d = deflection_rad
        blend = self.blend_deflection_rad
        if d >= blend:
            return d - self.backlash_rad
        if d <= -blend:
            return d + self.backlash_rad
        return d * (blend - self.backlash_rad) / blend

    def torque_nm(self, deflection_rad: float) -> float:
        """tau_l = k_s x compensated deflection, k_s by direction (compression for d > 0)."""
        e = self.compensated_deflection_rad(deflection_rad)
        k = self.stiffness_compression_nm_per_rad if e > 0.0 else self.stiffness_extension_nm_per_rad
        return k * e


# A Python class even when compiled: built every tick by records.builder (faster than a native one).
@mypyc_attr(native_class=False)
@dataclass(frozen=True, slots=True)
class SensedState:
    """The estimate of one tick."""

    timestamp_s: float
    fresh: bool
    motor_angle_rad: float  # theta_m, motor shaft
    worm_wheel_angle_rad: float  # theta_ww = theta_m / N
    knee_angle_rad: float  # theta_l, output encoder
    knee_velocity_rad_per_s: float  # filtered differentiation of theta_l
    deflection_rad: float  # theta_ww - theta_l, before backlash compensation
    compensated_deflection_rad: float
    torque_raw_nm: float  # before the Butterworth filter
    torque_nm: float  # filtered; the torque loop's measurement
    motor_velocity_rad_per_s: float  # motor shaft, as the drive measured it
    current_a: float
    statusword: int


_make_sensed_state = builder(SensedState)


# Compiled (controller/compiled.py), yet open to pure subclasses: the lockstep DUT's noisy sensing.
@mypyc_attr(allow_interpreted_subclasses=True)
class TorqueSensing:
    """Turns each DriveMeasurement into a SensedState; holds the filter states."""

    __slots__ = (
        "_cal_terms",
        "_calibration",
        "_gear",
        "_last_raw_velocity",
        "_previous_knee_rad",
        "_ticks_since_fresh",
        "_torque_filter",
        "_units",
        "_velocity_filter",
        "dt_s",
    )

    def __init__(
        self,
        calibration: SpringCalibration,
        sample_rate_hz: float,
        *,
        torque_cutoff_hz: float = TORQUE_FILTER_CUTOFF_HZ,
        velocity_cutoff_hz: float = 20.0,
        gear_ratio: float = GEAR_RATIO,
        units: DriveUnits = UNITS,
    ) -> None:
        if not (math.isfinite(sample_rate_hz) and sample_rate_hz > 0.0):
            raise ConfigurationError(f"sample_rate_hz={sample_rate_hz}: must be finite and > 0")
        if not (math.isfinite(gear_ratio) and gear_ratio > 0.0):
            raise ConfigurationError(f"gear_ratio={gear_ratio}: must be finite and > 0")
        self._units = units
        self.calibration = calibration
        self.dt_s = 1.0 / sample_rate_hz
        self._gear = gear_ratio
        self._torque_filter = Biquad.butterworth_lowpass(torque_cutoff_hz, sample_rate_hz)
        # Velocity from 2000-count encoder differences is coarse (0.63 rad/s per count at 200 Hz);
        # a lower cut-off than the torque path keeps the damping term of the impedance law quiet.
        self._velocity_filter = Biquad.butterworth_lowpass(velocity_cutoff_hz, sample_rate_hz)
        self._previous_knee_rad: float | None = None
        self._ticks_since_fresh = 1
        self._last_raw_velocity = 0.0

    @property
    def units(self) -> DriveUnits:
        """The drive layer's conversion the measurements come through (the orthosis's encoders)."""
        return self._units

    @property
    def calibration(self) -> SpringCalibration:
        return self._calibration

    @calibration.setter
    def calibration(self, calibration: SpringCalibration) -> None:
        """A new calibration (from the spring and backlash procedures) applies from the next tick."""
        self._calibration = calibration
        # The tick reads these as plain attributes rather than through the calibration object.
        self._cal_terms = (
            self._units.motor_angle_rad(calibration.motor_offset_counts),
            # The worm wheel's angle in the knee's frame at the motor offset.
            self._units.knee_angle_rad(calibration.output_offset_counts),
            calibration.blend_deflection_rad,
            -calibration.blend_deflection_rad,
            calibration.backlash_rad,
            calibration.blend_deflection_rad - calibration.backlash_rad,
            calibration.stiffness_compression_nm_per_rad,
            calibration.stiffness_extension_nm_per_rad,
        )

    def reset(self) -> None:
        """Forget the filter history; the next sample initialises the filters without a transient."""
        self._previous_knee_rad = None

    def update(self, feedback: DriveMeasurement) -> SensedState:
        (motor_offset_rad, ww_offset_rad, blend, neg_blend, backlash, blend_minus_backlash, k_comp, k_ext) = (
            self._cal_terms
        )
        theta_m = feedback.motor_angle_rad - motor_offset_rad
        theta_ww = theta_m / self._gear + ww_offset_rad
        # The knee angle is not shifted by the calibration: a backlash centred with the knee flexed
        # once made the flexed knee read as 0 rad, and the range limits then guarded the wrong angles.
        theta_l = feedback.knee_angle_rad
        deflection = theta_ww - theta_l
        # SpringCalibration.compensated_deflection_rad and .torque_nm, inlined (same arithmetic).
        if deflection >= blend:
            compensated = deflection - backlash
        elif deflection <= neg_blend:
            compensated = deflection + backlash
        else:
            compensated = deflection * blend_minus_backlash / blend
        torque_raw = (k_comp if compensated > 0.0 else k_ext) * compensated
        fresh = feedback.fresh
        previous = self._previous_knee_rad
        if previous is None:
            self._torque_filter.reset(torque_raw)
            self._velocity_filter.reset(0.0)
            raw_velocity = 0.0
            # Only a fresh set starts the history: before the drive's first one the counts read 0,
            # and a knee resting flexed would then read as a jump of its whole angle in one tick.
            if fresh:
                self._previous_knee_rad = theta_l
            self._ticks_since_fresh = 1
        elif not fresh:
            # A missed PDO repeats the old counts: hold the last velocity rather than read a stop.
            raw_velocity = self._last_raw_velocity
            self._ticks_since_fresh += 1
        else:
            raw_velocity = (theta_l - previous) / (self.dt_s * self._ticks_since_fresh)
            self._previous_knee_rad = theta_l
            self._ticks_since_fresh = 1
        self._last_raw_velocity = raw_velocity
        # Biquad.step inlined on each filter's own state (same arithmetic, transposed direct form II).
        f = self._velocity_filter
        knee_velocity = f._b0 * raw_velocity + f._z1
        f._z1 = f._b1 * raw_velocity - f._a1 * knee_velocity + f._z2
        f._z2 = f._b2 * raw_velocity - f._a2 * knee_velocity
        f = self._torque_filter
        torque = f._b0 * torque_raw + f._z1
        f._z1 = f._b1 * torque_raw - f._a1 * torque + f._z2
        f._z2 = f._b2 * torque_raw - f._a2 * torque
        return _make_sensed_state(
            feedback.timestamp_s,
            fresh,
            theta_m,
            theta_ww,
            theta_l,
            knee_velocity,
            deflection,
            compensated,
            torque_raw,
            torque,
            feedback.motor_velocity_rad_per_s,
            feedback.current_a,
            feedback.statusword,
        )
