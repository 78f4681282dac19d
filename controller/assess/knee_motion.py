"""Knee moves for the assessments: a velocity profile of the motor (knee speed times the gear ratio)
that ramps, cruises and brakes at a set acceleration, ended by a condition on what is measured.

The torque loop is bypassed (MotorVelocity): an assessment imposes the motion and measures the
torque the spring needs for it, as a clinician moving the shank does. The supervisor still clamps
the velocity set-point and trips on the measured torque and the range on the running controller.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
import numpy.typing as npt

from controller.control.published import GEAR_RATIO
from controller.errors import CalibrationError
from controller.identify.dut import DeviceUnderTest, DutSample, MotorVelocity


class MoveEnd(StrEnum):
    """Why a move ended."""

    RESISTANCE = "resistance"  # the patient's resistance reached the range-of-motion threshold
    TORQUE = "torque"  # the orthosis torque reached the protocol's cap
    RANGE = "range"  # the knee reached the allowed range (or the range found earlier)
    TIMEOUT = "timeout"


#: A stop condition: None to go on, or why to brake now.
StopCondition = Callable[[DutSample], MoveEnd | None]


@dataclass(frozen=True, slots=True)
class Move:
    """Every sample of one move (ramp, cruise and braking) and why it ended."""

    t_s: npt.NDArray[np.float64]
    knee_rad: npt.NDArray[np.float64]
    velocity_rad_per_s: npt.NDArray[np.float64]
    torque_nm: npt.NDArray[np.float64]
    commanded_rad_per_s: npt.NDArray[np.float64]
    ended: MoveEnd
    #: Knee angle when the stop condition fired (before braking).
    end_angle_rad: float

    @property
    def peak_speed_rad_per_s(self) -> float:
        return float(np.max(np.abs(self.commanded_rad_per_s))) if self.t_s.size else 0.0


def move(
    dut: DeviceUnderTest,
    velocity_rad_per_s: float,
    stop: StopCondition,
    *,
    acceleration_rad_per_s2: float,
    jerk_time_s: float,
    timeout_s: float,
) -> Move:
    """Ramp the knee to `velocity_rad_per_s` (signed), cruise until `stop` fires, brake to rest.

    The acceleration itself ramps over `jerk_time_s`: a step of acceleration would ring the shank on
    the spring (a lightly damped mode near 2 Hz) by I a, which reads as resistance.
    """
    dt = 1.0 / dut.loop_rate_hz
    jerk_step = acceleration_rad_per_s2 / jerk_time_s * dt
    target = velocity_rad_per_s
    samples: list[DutSample] = []
    commanded: list[float] = []
    v = a = 0.0
    ended: MoveEnd | None = None
    end_angle = dut.read().knee_angle_rad

    def tick() -> None:
        dut.apply(MotorVelocity(v * GEAR_RATIO))  # the motor turns N times the knee
        dut.step()
        samples.append(dut.read())
        commanded.append(v)

    for _ in range(max(1, round(timeout_s * dut.loop_rate_hz))):
        sample = dut.read()
        why = stop(sample)
        if why is not None:
            ended, end_angle = why, sample.knee_angle_rad
            break
        v, a = _towards(v, a, target, acceleration_rad_per_s2, jerk_step, dt)
        tick()
    if ended is None:
        ended, end_angle = MoveEnd.TIMEOUT, dut.read().knee_angle_rad
    while v != 0.0 or a != 0.0:  # brake with the same acceleration and jerk
        v, a = _towards(v, a, 0.0, acceleration_rad_per_s2, jerk_step, dt)
        tick()
    if ended is MoveEnd.TIMEOUT:
        raise CalibrationError(f"the knee did not reach its target within {timeout_s:.0f} s")
    return Move(
        t_s=np.array([s.t_s for s in samples]),
        knee_rad=np.array([s.knee_angle_rad for s in samples]),
        velocity_rad_per_s=np.array([s.knee_velocity_rad_per_s for s in samples]),
        torque_nm=np.array([s.measured_torque_nm for s in samples]),
        commanded_rad_per_s=np.array(commanded),
        ended=ended,
        end_angle_rad=end_angle,
    )


def _towards(
    v: float, a: float, target: float, a_max: float, jerk_step: float, dt: float
) -> tuple[float, float]:
    """One tick of a jerk-limited approach of `target` velocity: (velocity, acceleration)."""
    error = target - v
    if abs(error) < 1e-12 and abs(a) <= jerk_step:
        return target, 0.0
    direction = 1.0 if error > 0 else -1.0
    # Time to bring the acceleration back to zero, and the velocity gained meanwhile.
    ramp_down = a * a / (2.0 * jerk_step / dt)
    if direction * a > 0 and abs(error) <= ramp_down + abs(a) * dt:
        a -= direction * jerk_step  # start easing into the target
        if direction * a < 0:
            a = 0.0
    else:
        a = max(-a_max, min(a_max, a + direction * jerk_step))
    v_next = v + a * dt
    if (target - v_next) * direction < 0:  # never past the target
        return target, 0.0
    return v_next, a


def braking_distance_rad(speed_rad_per_s: float, acceleration_rad_per_s2: float, jerk_time_s: float) -> float:
    """Distance to rest from `speed_rad_per_s` with the jerk-limited braking of `move` (an upper
    bound: the acceleration ramps up and down over `jerk_time_s`)."""
    v, a = speed_rad_per_s, acceleration_rad_per_s2
    return v * v / (2.0 * a) + v * jerk_time_s / 2.0
