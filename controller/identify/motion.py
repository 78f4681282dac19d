"""Motor moves built on the velocity set-point, for procedures that position the motor."""

from __future__ import annotations

import math

from controller.control.published import MOTOR_ENCODER_COUNTS_PER_REV
from controller.errors import CalibrationError, ConfigurationError
from controller.identify.dut import DeviceUnderTest, DutSample, MotorVelocity

#: Time constant of the position servo on the velocity set-point: 3 Hz, well inside the EPOS
#: velocity loop (about 11 Hz) and the 200 Hz loop with its one-sample delay.
SERVO_TIME_CONSTANT_S = 0.05


def servo_velocity(target_counts: float, position_counts: int, max_rad_per_s: float) -> float:
    """Velocity set-point [rad/s] that closes the motor position on `target_counts` with a first-order
    response."""
    error_rad = 2.0 * math.pi * (target_counts - position_counts) / MOTOR_ENCODER_COUNTS_PER_REV
    velocity = error_rad / SERVO_TIME_CONSTANT_S
    return max(-max_rad_per_s, min(max_rad_per_s, velocity))


def hold_motor_at(
    dut: DeviceUnderTest, target_counts: float, duration_s: float, max_rad_per_s: float
) -> list[DutSample]:
    """Servo the motor on `target_counts` for `duration_s`; every sample of the period."""
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise ConfigurationError(f"duration_s={duration_s}: must be finite and > 0")
    ticks = max(1, round(duration_s * dut.loop_rate_hz))
    out: list[DutSample] = []
    for _ in range(ticks):
        dut.apply(
            MotorVelocity(servo_velocity(target_counts, dut.read().motor_position_counts, max_rad_per_s))
        )
        dut.step()
        out.append(dut.read())
    return out


def move_motor_to(
    dut: DeviceUnderTest,
    target_counts: float,
    max_rad_per_s: float,
    *,
    tolerance_counts: float = 20.0,
    timeout_s: float = 5.0,
) -> DutSample:
    """Servo the motor to `target_counts` and return the first sample within tolerance."""
    ticks = round(timeout_s * dut.loop_rate_hz)
    for _ in range(ticks):
        sample = dut.read()
        if abs(sample.motor_position_counts - target_counts) <= tolerance_counts:
            return sample
        dut.apply(MotorVelocity(servo_velocity(target_counts, sample.motor_position_counts, max_rad_per_s)))
        dut.step()
    raise CalibrationError(
        f"motor did not reach {target_counts:.0f} counts within {timeout_s} s "
        f"(at {dut.read().motor_position_counts} counts)"
    )
