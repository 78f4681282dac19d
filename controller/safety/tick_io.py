"""What the safety supervisor reads and returns each tick, and the check that its inputs are numbers.

Named tuples rather than frozen dataclasses: one of each is built every tick, and a frozen
dataclass's construction costs several microseconds here.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from controller.modes import ControlMode
from controller.safety.faults import FaultRecord
from controller.safety.states import DriveAction, SafetyState

_INF = math.inf


class SafetyInputs(NamedTuple):
    """Everything the supervisor needs from one tick, raw where possible.

    Times since a heartbeat may be +inf (never heard); NaN anywhere is a fault. Counts are the
    drive's int32 positions; they may wrap. Immutable (a named tuple: cheap to build every tick).
    """

    mode: ControlMode
    knee_angle_rad: float
    knee_velocity_rad_per_s: float
    deflection_rad: float  # theta_ww - theta_l after backlash compensation
    measured_torque_nm: float  # tau_l = k_s * deflection, filtered (CEP 2015 eq. 1 and sec. 3.1)
    motor_position_counts: int
    output_position_counts: int
    desired_torque_nm: float
    motor_velocity_command_rad_per_s: float  # omega_m^d, motor shaft
    feedback_fresh: bool  # the TPDO set answering the latest SYNC has arrived
    time_since_drive_heartbeat_s: float
    consecutive_overruns: int
    time_since_console_s: float
    time_since_backend_s: float
    session_active: bool
    enable_requested: bool  # edge-triggered: a rising edge asks for enable, a held level does not
    drive_verified: bool  # configured at boot and read back
    calibration_loaded: bool  # spring and backlash calibration loaded or done
    emcy_codes: tuple[int, ...] = ()  # EMCY error codes received since the previous tick
    motor_current_a: float = 0.0  # the drive's current actual (0x6078), same TPDO set
    motor_velocity_rad_per_s: float = 0.0  # the drive's velocity actual (0x606C), same TPDO set
    # Time from sending the previous SYNC to reading this feedback (inf: no SYNC yet or unknown).
    feedback_wait_s: float = _INF


def safety_inputs(
    *,
    mode: ControlMode,
    knee_angle_rad: float,
    knee_velocity_rad_per_s: float,
    deflection_rad: float,
    measured_torque_nm: float,
    motor_position_counts: int,
    output_position_counts: int,
    desired_torque_nm: float,
    motor_velocity_command_rad_per_s: float,
    feedback_fresh: bool,
    time_since_drive_heartbeat_s: float,
    consecutive_overruns: int,
    time_since_console_s: float,
    time_since_backend_s: float,
    session_active: bool,
    enable_requested: bool,
    drive_verified: bool,
    calibration_loaded: bool,
    emcy_codes: tuple[int, ...],
    motor_current_a: float,
    motor_velocity_rad_per_s: float,
    feedback_wait_s: float,
) -> SafetyInputs:
    """`SafetyInputs` by keyword, built positionally: compiled, the keywords are resolved when the
    caller is compiled and the tuple is built without the named tuple's keyword matching (22
    keywords cost about 4 us a tick against 0.6 us positional). The order is the class's, checked
    field by field by tests/controller/safety/test_tick_io.py."""
    return SafetyInputs(
        mode,
        knee_angle_rad,
        knee_velocity_rad_per_s,
        deflection_rad,
        measured_torque_nm,
        motor_position_counts,
        output_position_counts,
        desired_torque_nm,
        motor_velocity_command_rad_per_s,
        feedback_fresh,
        time_since_drive_heartbeat_s,
        consecutive_overruns,
        time_since_console_s,
        time_since_backend_s,
        session_active,
        enable_requested,
        drive_verified,
        calibration_loaded,
        emcy_codes,
        motor_current_a,
        motor_velocity_rad_per_s,
        feedback_wait_s,
    )


FLOAT_FIELDS = tuple(
    name
    for name, kind in SafetyInputs.__annotations__.items()
    if getattr(kind, "__forward_arg__", kind) in ("float", float)
)
TIME_FIELDS = frozenset(
    {"time_since_drive_heartbeat_s", "time_since_console_s", "time_since_backend_s", "feedback_wait_s"}
)


class SafetyOutput(NamedTuple):
    state: SafetyState
    drive_action: DriveAction
    allowed_torque_nm: float
    allowed_motor_velocity_rad_per_s: float
    torque_scale: float  # 0..1, the enable / stop ramp
    limit_flags: int  # LimitFlag bits, for telemetry
    new_faults: tuple[FaultRecord, ...] = ()
    active_fault: FaultRecord | None = None  # the fault that latched the current stop


def all_acceptable(inputs: SafetyInputs) -> bool:
    """Fast path: one sum is finite only if every term is (a false alarm on overflow is re-checked)."""
    total = (
        inputs.knee_angle_rad
        + inputs.knee_velocity_rad_per_s
        + inputs.deflection_rad
        + inputs.measured_torque_nm
        + inputs.desired_torque_nm
        + inputs.motor_velocity_command_rad_per_s
        + inputs.motor_current_a
        + inputs.motor_velocity_rad_per_s
    )
    if total - total != 0.0:
        return False
    # "Time since" may be +inf (never heard); NaN and -inf are refused.
    a = inputs.time_since_drive_heartbeat_s
    b = inputs.time_since_console_s
    c = inputs.time_since_backend_s
    d = inputs.feedback_wait_s
    return a == a and b == b and c == c and d == d and -_INF not in (a, b, c, d)


def unacceptable_fields(inputs: SafetyInputs) -> list[str]:
    return [
        name
        for name in FLOAT_FIELDS
        if not acceptable(float(getattr(inputs, name)), allow_inf=name in TIME_FIELDS)
    ]


def acceptable(value: float, *, allow_inf: bool) -> bool:
    if math.isnan(value):
        return False
    return (allow_inf and value > 0.0) or math.isfinite(value)


def as_count(value: int) -> int | None:
    """The count as an int, or None if it is not a finite number."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return int(value)
