"""The encoder and spring watchdogs: checks that need the previous fresh sample.

`Trackers` holds that memory; the supervisor keeps one and replaces it when the watchdogs re-arm
(a reset, a drive not yet verified).
"""

from __future__ import annotations

import math

from controller.safety.conditions import Condition, cond
from controller.safety.faults import FaultCode
from controller.safety.limits import (
    GEAR_RATIO,
    MOTOR_COUNTS_PER_REV,
    MOTOR_SIDE_INERTIA_KG_M2,
    MOTOR_TORQUE_CONSTANT_NM_PER_A,
    SafetyLimits,
)
from controller.safety.tick_io import SafetyInputs

_WHEEL_RAD_PER_MOTOR_COUNT = 2.0 * math.pi / (MOTOR_COUNTS_PER_REV * GEAR_RATIO)


class Trackers:
    """Per-tick memory of the encoder, bus and spring watchdogs."""

    __slots__ = (
        "motor_accel_rad_per_s2",
        "motor_frozen_since_s",
        "prev_motor_counts",
        "prev_motor_rad_per_s",
        "prev_output_counts",
        "spring_inconsistent",
        "stale_ticks",
        "ticks_since_fresh",
        "wheel_travel_since_output_change_rad",
    )

    def __init__(self) -> None:
        self.stale_ticks = 0
        self.ticks_since_fresh = 1
        self.prev_motor_counts: int | None = None
        self.prev_output_counts: int | None = None
        self.prev_motor_rad_per_s: float | None = None
        self.motor_frozen_since_s: float | None = None
        self.wheel_travel_since_output_change_rad = 0.0
        self.spring_inconsistent = 0  # consecutive loading samples with too little motor torque
        self.motor_accel_rad_per_s2 = math.nan  # between the last two fresh sets; NaN when unknown


def encoder_checks(
    inputs: SafetyInputs,
    limits: SafetyLimits,
    tr: Trackers,
    motor: int,
    output: int,
    now: float,
    last_sent_rad_per_s: float,
    found: list[Condition],
) -> None:
    if not inputs.feedback_fresh:
        tr.ticks_since_fresh += 1
        # A set is missing only once the drive has had its answer window since the SYNC: the
        # catch-up tick after a late one reads at once, before any drive could have answered.
        # (NaN waits are judged: only a measured short wait excuses a tick.)
        if not inputs.feedback_wait_s < limits.pdo_answer_window_s:
            tr.stale_ticks += 1
        if tr.stale_ticks > limits.max_stale_ticks:
            found.append(
                cond(
                    FaultCode.FEEDBACK_STALE,
                    stale_ticks=tr.stale_ticks,
                    limit_ticks=limits.max_stale_ticks,
                )
            )
        return
    ticks = tr.ticks_since_fresh
    tr.stale_ticks = 0
    tr.ticks_since_fresh = 1
    velocity = inputs.motor_velocity_rad_per_s
    prev_velocity = tr.prev_motor_rad_per_s
    tr.prev_motor_rad_per_s = velocity
    tr.motor_accel_rad_per_s2 = (
        math.nan if prev_velocity is None else (velocity - prev_velocity) / (ticks * limits.loop_period_s)
    )
    prev_motor, prev_output = tr.prev_motor_counts, tr.prev_output_counts
    tr.prev_motor_counts, tr.prev_output_counts = motor, output
    if prev_motor is None or prev_output is None:
        return
    d_motor = (motor - prev_motor + 0x80000000) % 0x100000000 - 0x80000000  # int32 wrap
    d_output = (output - prev_output + 0x80000000) % 0x100000000 - 0x80000000
    if abs(d_motor) > limits.motor_jump_counts * ticks:
        found.append(
            cond(
                FaultCode.MOTOR_ENCODER_JUMP,
                jump_counts=d_motor,
                ticks=ticks,
                limit_counts=limits.motor_jump_counts,
            )
        )
    if abs(d_output) > limits.output_jump_counts * ticks:
        found.append(
            cond(
                FaultCode.OUTPUT_ENCODER_JUMP,
                jump_counts=d_output,
                ticks=ticks,
                limit_counts=limits.output_jump_counts,
            )
        )
    # Motor frozen: it was told to turn (the command actually sent last tick) but did not.
    if d_motor == 0 and abs(last_sent_rad_per_s) >= limits.frozen_min_command_rad_per_s:
        if tr.motor_frozen_since_s is None:
            tr.motor_frozen_since_s = now
        frozen_s = now - tr.motor_frozen_since_s
        if frozen_s >= limits.frozen_window_s:
            found.append(
                cond(
                    FaultCode.MOTOR_ENCODER_FROZEN,
                    motor_position_counts=motor,
                    frozen_s=frozen_s,
                    command_rad_per_s=last_sent_rad_per_s,
                )
            )
    else:
        tr.motor_frozen_since_s = None
    # Output frozen: an intact spring cannot let the worm wheel travel further than its full
    # deflection span while the output stands still, so more travel proves a frozen encoder.
    if d_output != 0:
        tr.wheel_travel_since_output_change_rad = 0.0
    else:
        tr.wheel_travel_since_output_change_rad += d_motor * _WHEEL_RAD_PER_MOTOR_COUNT
        span = limits.deflection_max_rad - limits.deflection_min_rad
        travel = abs(tr.wheel_travel_since_output_change_rad)
        if travel > span:
            found.append(
                cond(
                    FaultCode.OUTPUT_ENCODER_FROZEN,
                    output_position_counts=output,
                    wheel_travel_rad=travel,
                    span_rad=span,
                )
            )


def spring_check(inputs: SafetyInputs, limits: SafetyLimits, tr: Trackers, found: list[Condition]) -> None:
    """A spring that carries the torque the encoders report needs the motor to push it there.

    While the motor turns the worm wheel into the loaded spring (velocity and torque of one sign),
    the motor's torque through the gear must at least balance the spring: k_t i - J_m dw_m/dt
    >= tau_l / N (CEP 2015 eq. 6-8; gear friction only adds to the current, so this holds for any
    worm-gear efficiency). A broken spring leaves only friction and inertia: the motor-side torque
    stays near zero while the encoders still show the deflection the loop asked for, which no
    other check can see when the leg is held. Rotor inertia is taken out with the velocity
    difference between fresh samples; the 50 Hz filter on the torque estimate and the drive's
    averaging are covered by the fraction (0.5 of the lossless bound) and by needing
    `spring_check_samples` consecutive loading samples short of it.
    """
    accel = tr.motor_accel_rad_per_s2
    if accel != accel:
        return  # no velocity difference yet
    velocity = inputs.motor_velocity_rad_per_s
    torque = inputs.measured_torque_nm
    if not (
        abs(torque) >= limits.spring_check_min_torque_nm
        and velocity * torque > 0.0
        and abs(velocity) >= limits.spring_check_min_speed_rad_per_s
    ):
        return  # not loading the spring: nothing to compare (unloading may be self-locked)
    motor_nm = MOTOR_TORQUE_CONSTANT_NM_PER_A * inputs.motor_current_a - MOTOR_SIDE_INERTIA_KG_M2 * accel
    motor_side_nm = GEAR_RATIO * motor_nm if torque > 0.0 else -GEAR_RATIO * motor_nm
    required_nm = limits.spring_check_fraction * abs(torque)
    if motor_side_nm >= required_nm:
        tr.spring_inconsistent = 0
        return
    tr.spring_inconsistent += 1
    if tr.spring_inconsistent >= limits.spring_check_samples:
        found.append(
            cond(
                FaultCode.SPRING_TORQUE_MISMATCH,
                measured_torque_nm=torque,
                motor_side_torque_nm=motor_side_nm,
                current_a=inputs.motor_current_a,
                samples=tr.spring_inconsistent,
                required_nm=required_nm,
            )
        )
