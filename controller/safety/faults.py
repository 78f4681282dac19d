"""Fault codes, their reactions and the record kept of each fault.

Four reactions exist (docs/safety.md, "The safe state of a stop, measured", says which fault takes
which and why). A protective stop ramps the torque to zero through the control loop and then holds or
frees the knee (the safe state of the exercise). A compliant stop sets the allowed torque to zero at
once and keeps the torque loop regulating zero interaction torque: the device lets the leg go where
it goes. Both need trustworthy sensors, so they are used for faults where the torque estimate is still
valid. A quick stop commands the drive's own quick stop (CiA 402: decelerate, then disable) and a
power-off disables the power stage at once; they are left for faults where the sensors, the drive or
the loop itself can no longer be trusted.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from controller.contract.enums import FaultCode as FaultCode  # its home is the contract


class FaultReaction(StrEnum):
    PROTECTIVE_STOP = "protective_stop"  # torque ramp to zero, then the mode's safe state
    QUICK_STOP = "quick_stop"  # the drive's quick stop (controlword), at once
    COMPLIANT_STOP = "compliant_stop"  # allowed torque zero at once, the torque loop keeps the knee free
    POWER_OFF = "power_off"  # power stage off at once (current to zero), no deceleration ramp


_P = FaultReaction.PROTECTIVE_STOP
_Q = FaultReaction.QUICK_STOP
_C = FaultReaction.COMPLIANT_STOP

#: Reaction per fault (docs/safety.md, "The safe state of a stop, measured"). A compliant stop
#: wherever the torque estimate and the loop remain trustworthy: the device stops pushing at once and
#: keeps regulating zero interaction torque, so a leg that keeps moving (walking, a spasm, a push) is
#: not held against a loaded spring; the quick stop where the sensors, the drive or the loop cannot be
#: trusted (a torque loop on them could push).
REACTIONS: dict[FaultCode, FaultReaction] = {
    FaultCode.TORQUE_LIMIT: _C,
    FaultCode.KNEE_OUT_OF_PATIENT_RANGE: _C,
    FaultCode.KNEE_OUT_OF_DEVICE_RANGE: _Q,  # the mechanism cannot be there: angle sensing is wrong
    FaultCode.KNEE_VELOCITY_LIMIT: _C,
    FaultCode.DEFLECTION_IMPLAUSIBLE: _Q,  # broken spring or encoder: no torque estimate left
    # The encoders still agree with each other, so the torque loop can ramp the (estimated) torque
    # down; with a broken spring that only recentres the deflection, which moves nothing.
    FaultCode.SPRING_TORQUE_MISMATCH: _P,
    FaultCode.MOTOR_ENCODER_FROZEN: _Q,
    FaultCode.OUTPUT_ENCODER_FROZEN: _Q,
    FaultCode.MOTOR_ENCODER_JUMP: _Q,
    FaultCode.OUTPUT_ENCODER_JUMP: _Q,
    FaultCode.LOOP_OVERRUN: _Q,
    FaultCode.FEEDBACK_STALE: _Q,
    FaultCode.DRIVE_HEARTBEAT_LOST: _Q,
    FaultCode.DRIVE_EMCY: _Q,
    FaultCode.DRIVE_NOT_VERIFIED: _Q,
    FaultCode.CALIBRATION_LOST: _Q,
    FaultCode.CONSOLE_LOST: _C,
    FaultCode.BACKEND_LOST: _C,
    FaultCode.NON_FINITE: _Q,
    # The clinician's stop: the device stops pushing at once and the gear is not locked under a leg
    # that keeps moving (a walking patient loads a held spring beyond the design torque).
    FaultCode.EMERGENCY_STOP: _C,
}

_TEMPLATES: dict[FaultCode, str] = {
    FaultCode.TORQUE_LIMIT: (
        "measured torque {measured_torque_nm:.2f} N m beyond the trip level of ±{trip_nm:.2f} N m"
    ),
    FaultCode.KNEE_OUT_OF_PATIENT_RANGE: (
        "knee angle {knee_angle_rad:.3f} rad beyond the patient range [{min_rad:.3f}, {max_rad:.3f}] rad "
        "by more than {margin_rad:.3f} rad"
    ),
    FaultCode.KNEE_OUT_OF_DEVICE_RANGE: (
        "knee angle {knee_angle_rad:.3f} rad outside the device range [{min_rad:.3f}, {max_rad:.3f}] rad: "
        "output encoder or angle offset fault"
    ),
    FaultCode.KNEE_VELOCITY_LIMIT: (
        "knee velocity {knee_velocity_rad_per_s:.2f} rad/s beyond the limit of ±{limit_rad_per_s:.2f} rad/s"
    ),
    FaultCode.DEFLECTION_IMPLAUSIBLE: (
        "spring deflection {deflection_rad:.4f} rad outside its physical range "
        "[{min_rad:.4f}, {max_rad:.4f}] rad: broken spring or encoder fault"
    ),
    FaultCode.SPRING_TORQUE_MISMATCH: (
        "the motor loaded the spring to {measured_torque_nm:.2f} N m with a motor-side torque of only "
        "{motor_side_torque_nm:.2f} N m (current {current_a:.2f} A) for {samples:.0f} samples; loading needs "
        "at least {required_nm:.2f} N m: broken spring or torque-sensing fault"
    ),
    FaultCode.MOTOR_ENCODER_FROZEN: (
        "motor encoder frozen at {motor_position_counts:.0f} counts for {frozen_s:.3f} s while "
        "{command_rad_per_s:.1f} rad/s was commanded: encoder fault or stalled motor"
    ),
    FaultCode.OUTPUT_ENCODER_FROZEN: (
        "output encoder frozen at {output_position_counts:.0f} counts while the worm wheel moved "
        "{wheel_travel_rad:.3f} rad, more than the spring can deflect ({span_rad:.3f} rad)"
    ),
    FaultCode.MOTOR_ENCODER_JUMP: (
        "motor encoder jumped {jump_counts:.0f} counts in {ticks:.0f} tick(s); "
        "at most {limit_counts:.0f} per tick are possible"
    ),
    FaultCode.OUTPUT_ENCODER_JUMP: (
        "output encoder jumped {jump_counts:.0f} counts in {ticks:.0f} tick(s); "
        "at most {limit_counts:.0f} per tick are possible"
    ),
    FaultCode.LOOP_OVERRUN: (
        "{consecutive_overruns:.0f} consecutive loop overruns (at most {limit:.0f} allowed)"
    ),
    FaultCode.FEEDBACK_STALE: (
        "no fresh drive feedback (PDO) for {stale_ticks:.0f} ticks (at most {limit_ticks:.0f} allowed)"
    ),
    FaultCode.DRIVE_HEARTBEAT_LOST: ("no drive heartbeat for {since_s:.3f} s (timeout {timeout_s:.3f} s)"),
    FaultCode.DRIVE_EMCY: "the drive sent emergency message(s) {detail}",
    FaultCode.DRIVE_NOT_VERIFIED: (
        "the drive's configuration is no longer verified while the device is enabled"
    ),
    FaultCode.CALIBRATION_LOST: (
        "the spring and backlash calibration is no longer loaded while the device is enabled"
    ),
    FaultCode.CONSOLE_LOST: (
        "no heartbeat from the clinician's console for {since_s:.3f} s during a session "
        "(timeout {timeout_s:.3f} s)"
    ),
    FaultCode.BACKEND_LOST: (
        "no message from the backend for {since_s:.3f} s during a session (timeout {timeout_s:.3f} s)"
    ),
    FaultCode.NON_FINITE: "non-finite value in {detail}",
    FaultCode.EMERGENCY_STOP: "emergency stop: {detail}",
}


@dataclass(frozen=True, slots=True)
class FaultRecord:
    """One fault as it happened: what, how the supervisor reacted, when, and the values seen."""

    code: FaultCode
    reaction: FaultReaction
    t_s: float  # supervisor clock at the tick the fault was latched
    message: str
    values: tuple[tuple[str, float], ...]

    @classmethod
    def create(
        cls,
        code: FaultCode,
        t_s: float,
        values: tuple[tuple[str, float], ...] = (),
        detail: str = "",
        reaction: FaultReaction | None = None,
    ) -> FaultRecord:
        """Build the record and its message from the code's template and the values; the reaction is
        the code's own unless the supervisor was given another table."""
        message = template_of(code).format(detail=detail, **dict(values))
        return cls(code=code, reaction=reaction or REACTIONS[code], t_s=t_s, message=message, values=values)

    def value(self, name: str) -> float:
        """The recorded value called `name` (KeyError if absent)."""
        for key, val in self.values:
            if key == name:
                return val
        raise KeyError(name)


def template_of(code: FaultCode) -> str:
    """The reason a clinician reads, with `{detail}` and the record's values to fill in."""
    return _TEMPLATES[code]
