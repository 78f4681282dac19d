"""The EPOS 24/5 velocity mode: PI on the motor velocity, current and speed saturation.

CEP 2015 eq. 12 writes the inner loop as tau_m = k_t (k_p + k_i/s)(omega_m^d - omega_m) with the
current loop ideal ("the desired current is equal to the actual current"). Here the same PI acts on
a low-passed encoder velocity (the EPOS "velocity actual value averaged"), its current demand is
limited to the peak current, falling back to the continuous current when an I^2 t estimate of the
winding heat says so (the EPOS thermal protection), and the set-point is limited to the motor's
maximum speed. Anti-windup: the integrator holds while the current is saturated in its direction,
and never exceeds the current limit itself.

SimulatedOrthosis runs this same law inlined on this object's state in its physics loop (one
method call per physics step would cost a third of the step); `update()` is the reference.
"""

from __future__ import annotations

import math

from controller.plant.parameters import DriveParameters

#: RE 40 148867 datasheet: thermal time constant of the winding, 41.6 s.
WINDING_THERMAL_TIME_CONSTANT_S = 41.6


class EposVelocityLoop:
    """State and law of the inner loop."""

    __slots__ = (
        "continuous_current_a",
        "current_a",
        "filter_rad_per_s",
        "heat_a2",
        "integral_a",
        "ki_a_per_rad",
        "kp_a_per_rad_s",
        "max_speed_rad_per_s",
        "measured_velocity_rad_per_s",
        "peak_current_a",
        "target_velocity_rad_per_s",
        "thermal_time_constant_s",
    )

    def __init__(self, drive: DriveParameters) -> None:
        self.kp_a_per_rad_s = drive.velocity_kp_a_per_rad_s
        self.ki_a_per_rad = drive.velocity_ki_a_per_rad
        self.peak_current_a = drive.peak_current_a
        self.continuous_current_a = drive.continuous_current_a
        self.max_speed_rad_per_s = drive.max_motor_speed_rad_per_s
        self.filter_rad_per_s = 2.0 * math.pi * drive.velocity_filter_hz
        self.thermal_time_constant_s = WINDING_THERMAL_TIME_CONSTANT_S
        self.target_velocity_rad_per_s = 0.0
        self.measured_velocity_rad_per_s = 0.0
        self.integral_a = 0.0
        self.current_a = 0.0
        self.heat_a2 = 0.0  # low-passed i^2, compared with the continuous current squared

    def set_target(self, velocity_rad_per_s: float) -> None:
        """Set point, clamped to the motor's maximum speed (EPOS max profile velocity)."""
        if not math.isfinite(velocity_rad_per_s):
            velocity_rad_per_s = 0.0
        m = self.max_speed_rad_per_s
        # max(-m, min(m, v)) as comparisons (called every SYNC)
        self.target_velocity_rad_per_s = (
            m if velocity_rad_per_s > m else (-m if velocity_rad_per_s < -m else velocity_rad_per_s)
        )

    @property
    def current_limit_a(self) -> float:
        """Peak current until the winding estimate reaches the continuous rating."""
        if self.heat_a2 < self.continuous_current_a**2:
            return self.peak_current_a
        return self.continuous_current_a

    def update(self, velocity_rad_per_s: float, dt_s: float, *, powered: bool = True) -> float:
        """Measure the shaft speed `velocity_rad_per_s`, return the new current demand (A)."""
        a = min(1.0, self.filter_rad_per_s * dt_s)
        vm = self.measured_velocity_rad_per_s + a * (velocity_rad_per_s - self.measured_velocity_rad_per_s)
        self.measured_velocity_rad_per_s = vm
        heat_rate = dt_s / self.thermal_time_constant_s
        if not powered:
            self.current_a = 0.0
            self.heat_a2 -= self.heat_a2 * heat_rate
            return 0.0
        err = self.target_velocity_rad_per_s - vm
        limit = self.current_limit_a
        integral = self.integral_a + self.ki_a_per_rad * err * dt_s
        demand = self.kp_a_per_rad_s * err + integral
        if demand > limit:
            demand = limit
            if err > 0.0:
                integral = self.integral_a
        elif demand < -limit:
            demand = -limit
            if err < 0.0:
                integral = self.integral_a
        self.integral_a = max(-limit, min(limit, integral))
        self.current_a = demand
        self.heat_a2 += (demand * demand - self.heat_a2) * heat_rate
        return demand

    def power_off(self) -> None:
        """Power stage off: no current, integrator cleared (the EPOS resets it on disable)."""
        self.integral_a = 0.0
        self.current_a = 0.0
        self.target_velocity_rad_per_s = 0.0
