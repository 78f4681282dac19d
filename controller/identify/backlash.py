"""Backlash centring at start-up (CEP 2015 sec. 3.1).

With the knee free and the spring unloaded, the motor turns slowly one way until the output encoder
moves one count (the worm wheel has crossed the play and now drives the spring and the leg), then
the other way until the output reads two counts below where it started. Between the two events the
worm wheel crossed the full play 2 b and drove the knee across exactly two output counts (from the
upper edge of the starting count to the lower edge of the one below, whether the leg stayed put or
gravity brought it back), so 2 b = motor travel / N - 2 x 2 pi / 2000. Two counts rather than one:
a hanging shank bounces off the contact like a pendulum and may cross the edge of its own count
back and forth, never two. The motor is then centred between the two events.
The error is the spring deflection needed to move the leg (a relaxed, hanging shank needs a few
1e-4 rad), well inside one output count; a preloaded spring would hide the play.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.control.published import (
    GEAR_RATIO,
    MOTOR_ENCODER_COUNTS_PER_REV,
    OUTPUT_ENCODER_COUNTS_PER_REV,
)
from controller.errors import CalibrationError, ConfigurationError
from controller.identify.dut import DeviceUnderTest, FreeKnee, MotorVelocity
from controller.identify.motion import move_motor_to
from controller.identify.progress import ProgressCallback, no_progress

_TWO_PI = 2.0 * math.pi
#: Output counts the knee is driven across between the two events (see the module docstring).
_BACK_COUNTS = 2


def motor_counts_to_worm_wheel_rad(counts: float, gear_ratio: float = GEAR_RATIO) -> float:
    """theta_ww = theta_m / N for a motor travel in encoder counts."""
    return _TWO_PI * counts / MOTOR_ENCODER_COUNTS_PER_REV / gear_ratio


def worm_wheel_rad_to_motor_counts(angle_rad: float, gear_ratio: float = GEAR_RATIO) -> float:
    return angle_rad * gear_ratio * MOTOR_ENCODER_COUNTS_PER_REV / _TWO_PI


@dataclass(frozen=True, slots=True)
class BacklashEstimate:
    """Result of the centring: half-width of the play and where its centre is."""

    backlash_rad: float  # half-width b (the paper's "± 0.0044 rad")
    contact_positive_counts: int  # motor position where the output first moved forward
    contact_negative_counts: int  # motor position where it read two counts below its start
    centre_motor_counts: int
    output_counts_at_centre: int


def estimate_backlash(
    contact_positive_counts: int,
    contact_negative_counts: int,
    gear_ratio: float = GEAR_RATIO,
    output_counts_per_rev: int = OUTPUT_ENCODER_COUNTS_PER_REV,
) -> tuple[float, float]:
    """Half-width of the play (rad at the worm wheel) and the centre (motor counts) from the two events."""
    travel = contact_positive_counts - contact_negative_counts
    full_play_rad = (
        motor_counts_to_worm_wheel_rad(travel, gear_ratio) - _BACK_COUNTS * _TWO_PI / output_counts_per_rev
    )
    if travel <= 0 or full_play_rad < 0.0:
        raise CalibrationError(
            f"contacts at {contact_positive_counts} and {contact_negative_counts} counts: the reverse "
            "contact must lie below the forward one (is the spring preloaded?)"
        )
    return full_play_rad / 2.0, (contact_positive_counts + contact_negative_counts) / 2.0


@dataclass(frozen=True, slots=True)
class BacklashSpec:
    speed_rad_per_s: float = (
        0.5  # motor shaft (about 5 rpm); 0.0033 rad/s at the worm wheel, ~3 s across the play
    )
    max_travel_rad: float = 0.05  # worm wheel; give up beyond this (no contact found)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed_rad_per_s) and 0.1 <= self.speed_rad_per_s <= 10.0):
            raise ConfigurationError(f"speed_rad_per_s={self.speed_rad_per_s}: must lie in [0.1, 10] rad/s")
        if not (math.isfinite(self.max_travel_rad) and 0.0 < self.max_travel_rad <= 0.2):
            raise ConfigurationError(f"max_travel_rad={self.max_travel_rad}: must lie in (0, 0.2] rad")


def _creep_until_output_moves(
    dut: DeviceUnderTest,
    velocity_rad_per_s: float,
    max_travel_rad: float,
    direction: int,
    reference: int,
    counts: int,
) -> int:
    """Turn at `velocity_rad_per_s` until the output reads `counts` counts beyond `reference` in
    `direction`."""
    start = dut.read()
    limit = worm_wheel_rad_to_motor_counts(max_travel_rad)
    dut.apply(MotorVelocity(velocity_rad_per_s))
    while True:
        dut.step()
        s = dut.read()
        if (s.output_position_counts - reference) * direction >= counts:
            return s.motor_position_counts
        if abs(s.motor_position_counts - start.motor_position_counts) > limit:
            dut.apply(MotorVelocity(0.0))
            raise CalibrationError(
                f"output encoder did not move within max_travel_rad={max_travel_rad} rad of motor travel: "
                "is the spring fitted and the knee free?"
            )


def centre_backlash(
    dut: DeviceUnderTest, spec: BacklashSpec | None = None, progress: ProgressCallback = no_progress
) -> BacklashEstimate:
    """CEP 2015 sec. 3.1 start-up centring; leaves the motor at the centre of the play."""
    spec = spec or BacklashSpec()
    progress(0.0, "backlash: free the knee (leg relaxed, shank hanging)")
    dut.set_fixture(FreeKnee())
    progress(0.1, "backlash: turning the motor forward until the output moves")
    start_counts = dut.read().output_position_counts
    forward = _creep_until_output_moves(dut, spec.speed_rad_per_s, spec.max_travel_rad, +1, start_counts, 1)
    progress(0.45, "backlash: turning the motor back until the output moves")
    backward = _creep_until_output_moves(
        dut, -spec.speed_rad_per_s, 2.0 * spec.max_travel_rad, -1, start_counts, _BACK_COUNTS
    )
    half_width, centre = estimate_backlash(forward, backward)
    progress(0.8, f"backlash: {half_width:.4f} rad; centring the motor")
    at_centre = move_motor_to(dut, centre, max_rad_per_s=4.0 * spec.speed_rad_per_s, tolerance_counts=2.0)
    dut.apply(MotorVelocity(0.0))
    progress(1.0, f"backlash: ± {half_width:.4f} rad, motor centred at {round(centre)} counts")
    return BacklashEstimate(
        backlash_rad=half_width,
        contact_positive_counts=forward,
        contact_negative_counts=backward,
        centre_motor_counts=round(centre),
        output_counts_at_centre=at_centre.output_position_counts,
    )
