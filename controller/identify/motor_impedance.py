"""Motor impedance test (Kong 2009 sec. V-B, eq. 35, Table III).

With the desired torque at zero the output is driven at imposed, constant velocities (a second,
stiff motor in the paper; the simulated patient here) and the resistive torque the actuator puts up
is fitted with f(w) = a1 + a2 sgn(w) + a3 w: bias, Coulomb friction, linear damping (least squares).
Resistive torque is the torque opposing the motion, -tau_l, so a lossy actuator has a2, a3 > 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from controller.errors import CalibrationError, ConfigurationError
from controller.identify.dut import DesiredTorque, DeviceUnderTest, ImposedKneeMotion
from controller.identify.progress import ProgressCallback, no_progress

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class ImpedanceFit:
    """Kong 2009 eq. 35 coefficients."""

    bias_nm: float  # a1
    friction_nm: float  # a2
    damping_nm_s_per_rad: float  # a3
    residual_rms_nm: float
    points: int

    def resistive_torque_nm(self, velocity_rad_per_s: npt.ArrayLike) -> FloatArray:
        w = np.asarray(velocity_rad_per_s, dtype=np.float64)
        return np.asarray(self.bias_nm + self.friction_nm * np.sign(w) + self.damping_nm_s_per_rad * w)


def fit_motor_impedance(
    velocity_rad_per_s: npt.ArrayLike,
    resistive_torque_nm: npt.ArrayLike,
    *,
    min_speed_rad_per_s: float = 0.05,
) -> ImpedanceFit:
    """Least-squares fit of f(w) = a1 + a2 sgn(w) + a3 w; points slower than `min_speed` are left out
    (sgn is undefined there and the stick-slip region is not what eq. 35 describes)."""
    w = np.asarray(velocity_rad_per_s, dtype=np.float64)
    tau = np.asarray(resistive_torque_nm, dtype=np.float64)
    if w.shape != tau.shape or w.ndim != 1:
        raise ConfigurationError(f"resistive_torque_nm: shape {tau.shape} must match velocity {w.shape}")
    if not (np.all(np.isfinite(w)) and np.all(np.isfinite(tau))):
        raise ConfigurationError("velocity_rad_per_s / resistive_torque_nm: contain non-finite samples")
    keep = np.abs(w) >= min_speed_rad_per_s
    w, tau = w[keep], tau[keep]
    if np.count_nonzero(w > 0) < 2 or np.count_nonzero(w < 0) < 2:
        raise CalibrationError("motor impedance fit needs at least two points each way above min_speed")
    design = np.column_stack([np.ones_like(w), np.sign(w), w])
    coef, *_ = np.linalg.lstsq(design, tau, rcond=None)
    resid = tau - design @ coef
    return ImpedanceFit(
        float(coef[0]), float(coef[1]), float(coef[2]), float(np.sqrt(np.mean(resid**2))), int(w.size)
    )


@dataclass(frozen=True, slots=True)
class ImpedanceTestSpec:
    """Constant-velocity strokes between two knee angles, one pair (flex, extend) per speed."""

    speeds_rad_per_s: tuple[float, ...] = (0.25, 0.5, 1.0, 1.5, 2.0)
    low_angle_rad: float = 0.3
    high_angle_rad: float = 1.1
    settle_fraction: float = 0.3  # the start of each stroke is left out (acceleration)

    def __post_init__(self) -> None:
        if not self.speeds_rad_per_s:
            raise ConfigurationError("speeds_rad_per_s: must not be empty")
        for v in self.speeds_rad_per_s:
            if not (math.isfinite(v) and 0.05 <= v <= 4.0):
                raise ConfigurationError(f"speeds_rad_per_s: {v} must lie in [0.05, 4.0] rad/s")
        if not (0.0 <= self.low_angle_rad < self.high_angle_rad <= 1.8):
            raise ConfigurationError(
                f"low_angle_rad={self.low_angle_rad}, high_angle_rad={self.high_angle_rad}: "
                "need 0 <= low < high <= 1.8"
            )
        if not 0.0 <= self.settle_fraction < 0.9:
            raise ConfigurationError(f"settle_fraction={self.settle_fraction}: must lie in [0, 0.9)")


def _stroke_profile(spec: ImpedanceTestSpec) -> tuple[list[tuple[float, float, float, float]], float]:
    """(start time, duration, start angle, velocity) of each stroke after a 2 s approach."""
    strokes: list[tuple[float, float, float, float]] = []
    t = 2.0
    span = spec.high_angle_rad - spec.low_angle_rad
    for v in spec.speeds_rad_per_s:
        for start, vel in ((spec.low_angle_rad, v), (spec.high_angle_rad, -v)):
            strokes.append((t, span / v, start, vel))
            t += span / v
    return strokes, t


@dataclass(frozen=True, slots=True)
class ImpedanceTestResult:
    fit: ImpedanceFit
    velocity_rad_per_s: FloatArray
    resistive_torque_nm: FloatArray


def motor_impedance_test(
    dut: DeviceUnderTest, spec: ImpedanceTestSpec | None = None, *, progress: ProgressCallback = no_progress
) -> ImpedanceTestResult:
    """Kong 2009 Fig. 17 / Table III with the torque loop asked for zero torque."""
    spec = spec or ImpedanceTestSpec()
    strokes, total_s = _stroke_profile(spec)
    low = spec.low_angle_rad

    def profile(t_s: float) -> tuple[float, float]:
        if t_s < 2.0:
            u = max(t_s, 0.0) / 2.0
            return low * (3.0 * u * u - 2.0 * u**3), low * 3.0 * u * (1.0 - u)
        for start, duration, angle, vel in strokes:
            if t_s < start + duration:
                return angle + vel * (t_s - start), vel
        return low, 0.0

    progress(0.0, "motor impedance: the output is driven at constant speeds, desired torque 0")
    dut.set_fixture(ImposedKneeMotion(profile, "constant-velocity strokes"))
    rate = dut.loop_rate_hz
    n = round(total_s * rate)
    velocity: list[float] = []
    torque: list[float] = []
    stroke = 0
    for k in range(n):
        dut.apply(DesiredTorque(0.0))
        dut.step()
        s = dut.read()
        t = k / rate
        while stroke < len(strokes) and t >= strokes[stroke][0] + strokes[stroke][1]:
            stroke += 1
            progress(0.95 * stroke / len(strokes), f"motor impedance: stroke {stroke}/{len(strokes)}")
        if stroke < len(strokes):
            start, duration, _, _ = strokes[stroke]
            if t >= start + spec.settle_fraction * duration:
                velocity.append(s.knee_velocity_rad_per_s)
                torque.append(-s.measured_torque_nm)
    w = np.asarray(velocity)
    tau = np.asarray(torque)
    fit = fit_motor_impedance(w, tau)
    progress(
        1.0,
        f"motor impedance: a1 {fit.bias_nm:.3g} N m, a2 {fit.friction_nm:.3g} N m, "
        f"a3 {fit.damping_nm_s_per_rad:.3g} N m s/rad",
    )
    return ImpedanceTestResult(fit, w, tau)
