"""Spring calibration (CEP 2015 sec. 3.1, Fig. 7): position steps loading and unloading the spring.

With the knee clamped, the motor steps the worm wheel by 0.14 deg, dwells (10 s in the paper) and
the deflection theta_m / N - theta_l is paired with the torque of an independent reference (the
ATI Gamma SI-65-5 torque sensor in the paper; the simulator's ground truth here), loading and
unloading, in compression and extension. A line is fitted per direction to the points beyond the
blend deflection (0.01 rad); where each line crosses zero torque is the edge of the play, so the
two intercepts give the backlash half-width and any offset of the motor's centre, and the
compensation lines join the origin to the regression lines at ± 0.01 rad (controller.control.sensing).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from controller.control.published import (
    BACKLASH_BLEND_DEFLECTION_RAD,
    GEAR_RATIO,
    MOTOR_ENCODER_COUNTS_PER_REV,
    OUTPUT_ENCODER_COUNTS_PER_REV,
)
from controller.control.sensing import SpringCalibration
from controller.errors import CalibrationError, ConfigurationError
from controller.identify.backlash import worm_wheel_rad_to_motor_counts
from controller.identify.dut import DeviceUnderTest, DutSample, HeldKnee, MotorVelocity
from controller.identify.motion import hold_motor_at
from controller.identify.progress import ProgressCallback, no_progress

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True, slots=True)
class SpringPoint:
    deflection_rad: float  # theta_m / N - theta_l, measured, backlash included
    torque_nm: float  # reference torque
    loading: bool  # True while |deflection| grows


@dataclass(frozen=True, slots=True)
class LineFit:
    """torque = stiffness (deflection - zero_deflection)."""

    stiffness_nm_per_rad: float
    zero_deflection_rad: float
    residual_rms_nm: float
    points: int


def fit_line(deflection_rad: npt.ArrayLike, torque_nm: npt.ArrayLike) -> LineFit:
    d = np.asarray(deflection_rad, dtype=np.float64)
    t = np.asarray(torque_nm, dtype=np.float64)
    if d.size < 3 or float(np.ptp(d)) == 0.0:
        raise CalibrationError(f"regression needs at least 3 distinct deflections, got {d.size}")
    slope, intercept = np.polyfit(d, t, 1)
    resid = t - (slope * d + intercept)
    if slope <= 0.0:
        raise CalibrationError(f"fitted stiffness {slope:.3g} N m/rad: must be positive")
    return LineFit(float(slope), float(-intercept / slope), float(np.sqrt(np.mean(resid**2))), int(d.size))


@dataclass(frozen=True, slots=True)
class SpringFit:
    compression: LineFit
    extension: LineFit
    compression_loading: LineFit
    compression_unloading: LineFit
    extension_loading: LineFit
    extension_unloading: LineFit
    blend_deflection_rad: float

    @property
    def backlash_rad(self) -> float:
        """Half-width of the play: half the distance between the zero-torque intercepts."""
        return (self.compression.zero_deflection_rad - self.extension.zero_deflection_rad) / 2.0

    @property
    def centre_offset_rad(self) -> float:
        """Where the middle of the play lies in measured deflection (0 when the motor was centred)."""
        return (self.compression.zero_deflection_rad + self.extension.zero_deflection_rad) / 2.0


def fit_spring(
    points: list[SpringPoint], blend_deflection_rad: float = BACKLASH_BLEND_DEFLECTION_RAD
) -> SpringFit:
    """Linear regression per direction on the points beyond ± blend_deflection_rad (CEP 2015 Fig. 7)."""
    if not (math.isfinite(blend_deflection_rad) and 0.0 < blend_deflection_rad <= 0.1):
        raise ConfigurationError(f"blend_deflection_rad={blend_deflection_rad}: must lie in (0, 0.1] rad")

    def select(compression: bool, loading: bool | None) -> tuple[list[float], list[float]]:
        chosen = [
            p
            for p in points
            if (
                p.deflection_rad > blend_deflection_rad
                if compression
                else p.deflection_rad < -blend_deflection_rad
            )
            and (loading is None or p.loading == loading)
        ]
        return [p.deflection_rad for p in chosen], [p.torque_nm for p in chosen]

    def fit(compression: bool, loading: bool | None) -> LineFit:
        d, t = select(compression, loading)
        side = "compression" if compression else "extension"
        try:
            return fit_line(d, t)
        except CalibrationError as exc:
            raise CalibrationError(f"{side} beyond ± {blend_deflection_rad} rad: {exc}") from None

    fit_ = SpringFit(
        compression=fit(True, None),
        extension=fit(False, None),
        compression_loading=fit(True, True),
        compression_unloading=fit(True, False),
        extension_loading=fit(False, True),
        extension_unloading=fit(False, False),
        blend_deflection_rad=blend_deflection_rad,
    )
    if not 0.0 <= fit_.backlash_rad < blend_deflection_rad:
        raise CalibrationError(
            f"backlash {fit_.backlash_rad:.4g} rad from the intercepts: must lie in "
            f"[0, {blend_deflection_rad}) rad"
        )
    return fit_


@dataclass(frozen=True, slots=True)
class SpringCalibrationSpec:
    step_deg: float = 0.14  # worm wheel step (CEP 2015 sec. 3.1)
    dwell_s: float = 10.0  # per step (CEP 2015: 10 s)
    max_deflection_rad: float = 0.08  # ~8 N m on spring 3
    average_fraction: float = 0.5  # the last half of each dwell is averaged
    blend_deflection_rad: float = BACKLASH_BLEND_DEFLECTION_RAD
    max_rad_per_s: float = 20.0  # motor shaft, about 190 rpm

    def __post_init__(self) -> None:
        checks = (
            ("step_deg", self.step_deg, 0.01, 2.0),
            ("dwell_s", self.dwell_s, 0.05, 60.0),
            ("max_deflection_rad", self.max_deflection_rad, 0.02, 0.15),
            ("average_fraction", self.average_fraction, 0.05, 1.0),
            ("max_rad_per_s", self.max_rad_per_s, 0.1, 200.0),
        )
        for name, value, low, high in checks:
            if not (math.isfinite(value) and low <= value <= high):
                raise ConfigurationError(f"{name}={value}: must be finite, within [{low}, {high}]")
        if self.max_deflection_rad < 2.0 * self.blend_deflection_rad:
            raise ConfigurationError(
                f"max_deflection_rad={self.max_deflection_rad}: must be at least twice "
                f"blend_deflection_rad={self.blend_deflection_rad} to leave points for the regression"
            )

    def targets_rad(self) -> list[tuple[float, bool]]:
        """Worm-wheel targets relative to the centre, with the loading flag: out and back, each way."""
        step = math.radians(self.step_deg)
        n = math.floor(self.max_deflection_rad / step)
        out = [(k * step, True) for k in range(1, n + 1)]
        back = [(k * step, False) for k in range(n - 1, -1, -1)]
        compression = out + back
        return compression + [(-d, loading) for d, loading in compression]


@dataclass(frozen=True, slots=True)
class SpringCalibrationResult:
    calibration: SpringCalibration
    fit: SpringFit
    points: tuple[SpringPoint, ...]


def _deflection_rad(s: DutSample, motor_offset: float, output_offset: int) -> float:
    ww = _TWO_PI * (s.motor_position_counts - motor_offset) / MOTOR_ENCODER_COUNTS_PER_REV / GEAR_RATIO
    knee = _TWO_PI * (s.output_position_counts - output_offset) / OUTPUT_ENCODER_COUNTS_PER_REV
    return ww - knee


def calibrate_spring(
    dut: DeviceUnderTest,
    spec: SpringCalibrationSpec | None = None,
    *,
    motor_offset_counts: int | None = None,
    output_offset_counts: int | None = None,
    progress: ProgressCallback = no_progress,
) -> SpringCalibrationResult:
    """Step, dwell, average, regress; returns the SpringCalibration the controller loads.

    The offsets default to the present motor and output positions (the motor centred in the play,
    e.g. by controller.identify.backlash.centre_backlash, just before).
    """
    spec = spec or SpringCalibrationSpec()
    if not dut.has_reference_torque:
        raise CalibrationError("spring calibration needs a reference torque (external sensor or simulator)")
    progress(0.0, "spring: clamp the knee")
    dut.set_fixture(HeldKnee())
    first = dut.read()
    m0 = float(first.motor_position_counts if motor_offset_counts is None else motor_offset_counts)
    o0 = first.output_position_counts if output_offset_counts is None else output_offset_counts
    targets = spec.targets_rad()
    points: list[SpringPoint] = []
    for i, (target, loading) in enumerate(targets):
        samples = hold_motor_at(
            dut, m0 + worm_wheel_rad_to_motor_counts(target), spec.dwell_s, spec.max_rad_per_s
        )
        tail = samples[-max(1, round(len(samples) * spec.average_fraction)) :]
        refs = [s.reference_torque_nm for s in tail if s.reference_torque_nm is not None]
        if len(refs) != len(tail):
            raise CalibrationError("reference torque missing during a dwell")
        deflection = float(np.mean([_deflection_rad(s, m0, o0) for s in tail]))
        points.append(SpringPoint(deflection, float(np.mean(refs)), loading))
        progress((i + 1) / len(targets) * 0.95, f"spring: step {i + 1}/{len(targets)}, {deflection:+.4f} rad")
    hold_motor_at(dut, m0, 0.2, spec.max_rad_per_s)
    dut.apply(MotorVelocity(0.0))
    fit = fit_spring(points, spec.blend_deflection_rad)
    centre_counts = round(m0 + worm_wheel_rad_to_motor_counts(fit.centre_offset_rad))
    calibration = SpringCalibration(
        stiffness_extension_nm_per_rad=fit.extension.stiffness_nm_per_rad,
        stiffness_compression_nm_per_rad=fit.compression.stiffness_nm_per_rad,
        backlash_rad=fit.backlash_rad,
        motor_offset_counts=centre_counts,
        output_offset_counts=o0,
        blend_deflection_rad=spec.blend_deflection_rad,
    )
    progress(
        1.0,
        f"spring: k_ext {calibration.stiffness_extension_nm_per_rad:.1f}, k_comp "
        f"{calibration.stiffness_compression_nm_per_rad:.1f} N m/rad, "
        f"backlash ± {calibration.backlash_rad:.4f} rad",
    )
    return SpringCalibrationResult(calibration, fit, tuple(points))
