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

from controller.contract.motion import DEFAULT_APPROACH_S, VelocityStrokeMotion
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
    """Constant-velocity strokes between two knee angles, one pair (flex, extend) per speed.

    Each stroke is a trapezoid of velocity: it accelerates at `acceleration_rad_per_s2`, cruises and
    decelerates to rest at the other angle. Only the cruise is fitted, from `settle_s` after it
    begins: eq. 35 describes the impedance at constant velocity, and a torque loop with integral
    action (PI, the DOB's 1/(1 - Q)) answers a step of imposed velocity with a transient that decays
    but is not an impedance. A velocity step at each reversal (an infinitely stiff second motor)
    would excite that transient in every stroke, and at 2 rad/s a stroke of 0.4 s is all transient.
    """

    speeds_rad_per_s: tuple[float, ...] = (0.25, 0.5, 1.0, 1.5, 2.0)
    low_angle_rad: float = 0.2
    high_angle_rad: float = 1.4
    acceleration_rad_per_s2: float = 10.0
    settle_s: float = 0.25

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
        if not (math.isfinite(self.acceleration_rad_per_s2) and 0.5 <= self.acceleration_rad_per_s2 <= 200.0):
            raise ConfigurationError(
                f"acceleration_rad_per_s2={self.acceleration_rad_per_s2}: must lie in [0.5, 200] rad/s^2"
            )
        if not (math.isfinite(self.settle_s) and 0.0 <= self.settle_s <= 5.0):
            raise ConfigurationError(f"settle_s={self.settle_s}: must lie in [0, 5] s")
        span = self.high_angle_rad - self.low_angle_rad
        for v in self.speeds_rad_per_s:
            ramp_s = v / self.acceleration_rad_per_s2
            if span / v - ramp_s <= self.settle_s:
                raise ConfigurationError(
                    f"speeds_rad_per_s: at {v} rad/s the cruise over {span:.2f} rad lasts "
                    f"{span / v - ramp_s:.2f} s, not more than settle_s={self.settle_s} s"
                )

    def motion(self) -> VelocityStrokeMotion:
        """The strokes the output is driven through, after a 2 s approach to the low angle."""
        return VelocityStrokeMotion(
            speeds_rad_per_s=self.speeds_rad_per_s,
            low_angle_rad=self.low_angle_rad,
            high_angle_rad=self.high_angle_rad,
            acceleration_rad_per_s2=self.acceleration_rad_per_s2,
            approach_s=DEFAULT_APPROACH_S,
        )


@dataclass(frozen=True, slots=True)
class ImpedanceTestResult:
    fit: ImpedanceFit
    velocity_rad_per_s: FloatArray
    resistive_torque_nm: FloatArray
    motion_offset_s: float  # how late the measured strokes ran on the procedure's clock


#: How far the imposed motion may run ahead of or behind the procedure's clock, s: the rig (or the
#: simulator in another process) starts it when the fixture is set, the procedure once confirmed.
MAX_MOTION_OFFSET_S = 1.0


def motion_offset_ticks(measured_angle_rad: FloatArray, planned_angle_rad: FloatArray, max_ticks: int) -> int:
    """Ticks by which the measured angle lags the plan (negative: leads), by least squares.

    `planned_angle_rad` holds the plan from `max_ticks` before the first measured tick to `max_ticks`
    after the last one; the offset minimises the mean squared difference.
    """
    n = measured_angle_rad.size
    if planned_angle_rad.size != n + 2 * max_ticks:
        raise ConfigurationError(
            f"planned_angle_rad: {planned_angle_rad.size} samples, {n + 2 * max_ticks} expected"
        )
    errors = [
        float(np.mean((measured_angle_rad - planned_angle_rad[max_ticks - lag : max_ticks - lag + n]) ** 2))
        for lag in range(-max_ticks, max_ticks + 1)
    ]
    return int(np.argmin(errors)) - max_ticks


def motor_impedance_test(
    dut: DeviceUnderTest, spec: ImpedanceTestSpec | None = None, *, progress: ProgressCallback = no_progress
) -> ImpedanceTestResult:
    """Kong 2009 Fig. 17 / Table III with the torque loop asked for zero torque.

    The fitted windows are placed on the strokes as measured: the offset between the procedure's
    clock and the imposed motion (which starts when the fixture is set, on a rig or in the simulator)
    is found from the knee angle before the cruise samples are picked.
    """
    spec = spec or ImpedanceTestSpec()
    motion = spec.motion()
    strokes = motion.strokes()
    progress(0.0, "motor impedance: the output is driven at constant speeds, desired torque 0")
    dut.set_fixture(ImposedKneeMotion(motion, "constant-velocity strokes"))
    rate = dut.loop_rate_hz
    lead = round(motion.approach_s * rate)
    n = lead + round(motion.duration_s * rate)
    angle = np.empty(n)
    velocity = np.empty(n)
    torque = np.empty(n)
    index = 0
    for k in range(n):
        dut.apply(DesiredTorque(0.0))
        dut.step()
        s = dut.read()
        angle[k], velocity[k], torque[k] = s.knee_angle_rad, s.knee_velocity_rad_per_s, -s.measured_torque_nm
        t = k / rate - motion.approach_s
        while index < len(strokes) and t >= strokes[index].start_s + strokes[index].duration_s:
            index += 1
            progress(0.95 * index / len(strokes), f"motor impedance: stroke {index}/{len(strokes)}")
    dut.apply(DesiredTorque(0.0))
    max_ticks = round(MAX_MOTION_OFFSET_S * rate)
    strokes_part = slice(lead, n)
    plan_t = (np.arange(lead - max_ticks, n + max_ticks) - lead) / rate
    planned = np.array([motion.at(float(t))[0] for t in plan_t])
    lag = motion_offset_ticks(angle[strokes_part], planned, max_ticks)
    # Motion time of every measured tick, with the offset removed.
    t_motion = (np.arange(n) - lead - lag) / rate
    keep = np.zeros(n, dtype=bool)
    for stroke in strokes:
        u = t_motion - stroke.start_s
        keep |= (u >= stroke.ramp_s + spec.settle_s) & (u < stroke.ramp_s + stroke.cruise_s)
    w = velocity[keep]
    tau = torque[keep]
    fit = fit_motor_impedance(w, tau)
    progress(
        1.0,
        f"motor impedance: a1 {fit.bias_nm:.3g} N m, a2 {fit.friction_nm:.3g} N m, "
        f"a3 {fit.damping_nm_s_per_rad:.3g} N m s/rad (motion offset {lag / rate * 1000:.0f} ms)",
    )
    return ImpedanceTestResult(fit, w, tau, lag / rate)
