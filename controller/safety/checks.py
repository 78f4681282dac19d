"""Every fault condition of one tick, in the order the supervisor has always judged them.

`moving`: the drive runs or holds (the start-up prerequisites are then faults); `drive_runs`: the
drive runs the torque loop (the console and backend watchdogs are then armed, in a session or not).
"""

from __future__ import annotations

from controller.safety.conditions import Condition, cond, drive_checks, sensor_checks
from controller.safety.encoder_watch import Trackers, encoder_checks, spring_check
from controller.safety.faults import FaultCode
from controller.safety.limits import SafetyLimits
from controller.safety.tick_io import SafetyInputs, all_acceptable, as_count, unacceptable_fields


def tick_conditions(
    inputs: SafetyInputs,
    limits: SafetyLimits,
    trackers: Trackers,
    moving: bool,
    drive_runs: bool,
    last_sent_rad_per_s: float,
    now: float,
) -> list[Condition]:
    """Every fault condition true this tick (recorded only on its onset)."""
    found: list[Condition] = []
    motor_counts = inputs.motor_position_counts
    output_counts = inputs.output_position_counts
    counts_ok = type(motor_counts) is int and type(output_counts) is int
    if not counts_ok:
        m, o = as_count(motor_counts), as_count(output_counts)
        counts_ok = m is not None and o is not None
        if counts_ok:
            motor_counts, output_counts = int(motor_counts), int(output_counts)
    if not (counts_ok and all_acceptable(inputs)):
        bad = unacceptable_fields(inputs)
        if as_count(inputs.motor_position_counts) is None:
            bad.append("motor_position_counts")
        if as_count(inputs.output_position_counts) is None:
            bad.append("output_position_counts")
        if bad:
            found.append((FaultCode.NON_FINITE, (), ", ".join(bad)))
    verified = inputs.drive_verified
    if moving:
        if not verified:
            found.append((FaultCode.DRIVE_NOT_VERIFIED, (), ""))
        if not inputs.calibration_loaded:
            found.append((FaultCode.CALIBRATION_LOST, (), ""))
    # Armed whenever the drive runs the loop, in a session or in a stop that keeps it running.
    if inputs.session_active or drive_runs:
        if inputs.time_since_console_s > limits.console_timeout_s:
            found.append(
                cond(
                    FaultCode.CONSOLE_LOST,
                    since_s=inputs.time_since_console_s,
                    timeout_s=limits.console_timeout_s,
                )
            )
        if inputs.time_since_backend_s > limits.backend_timeout_s:
            found.append(
                cond(
                    FaultCode.BACKEND_LOST,
                    since_s=inputs.time_since_backend_s,
                    timeout_s=limits.backend_timeout_s,
                )
            )
    if not verified:
        return found  # the bus and encoder watchdogs arm once the drive is verified
    drive_checks(inputs, limits, found)
    if counts_ok:
        encoder_checks(inputs, limits, trackers, motor_counts, output_counts, now, last_sent_rad_per_s, found)
    if inputs.calibration_loaded:
        sensor_checks(inputs, limits, found)
        if not moving:
            trackers.spring_inconsistent = 0
        elif counts_ok and inputs.feedback_fresh:
            spring_check(inputs, limits, trackers, found)
    return found
