"""Messages on the controller link.

Telemetry samples travel as msgpack arrays in the order of `TelemetrySample` fields, so a sample
costs about 150 bytes; the backend rebuilds them with `TelemetrySample.from_row`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from enum import StrEnum
from operator import attrgetter
from typing import Any


class CommandKind(StrEnum):
    ENABLE = "enable"
    DISABLE = "disable"
    STOP = "stop"  # protective stop: ramp torque to zero
    ESTOP = "estop"  # quick stop of the drive, highest priority
    SET_MODE = "set_mode"
    SET_TORQUE_CONTROLLER = "set_torque_controller"
    LOAD_SCHEDULE = "load_schedule"
    SET_IMPEDANCE = "set_impedance"  # live stiffness / damping change within limits
    SET_LIMITS = "set_limits"  # per-patient torque and range limits
    CALIBRATE = "calibrate"
    START_TEST = "start_test"
    ASSESS = "assess"  # a knee assessment of the seated patient (controller/assess/)
    ASSIST = "assist"  # assist-as-needed on the session's schedule (controller/assist/)
    RESET_FAULT = "reset_fault"
    STATUS = "status"
    REPLAY = "replay"  # resend telemetry from the ring buffer, from a sequence number
    HEARTBEAT = "heartbeat"  # the clinician console is alive
    OPEN_SESSION = "open_session"  # the backend opens the session motion commands need
    CLOSE_SESSION = "close_session"  # ends it: motion stops, motion commands are refused again


@dataclass(frozen=True, slots=True)
class TelemetrySample:
    """One control tick, everything a clinician or an engineer may want to see or export."""

    seq: int
    t_s: float  # controller clock since start
    unix_time_s: float
    drive_state: str  # CiA 402 state name
    mode: str  # ControlMode value
    torque_controller: str  # TorqueControllerKind value
    gait_phase: str  # GaitPhase value or "" outside walking
    gait_progress: float  # 0..1 within the gait cycle
    knee_angle_rad: float
    knee_velocity_rad_per_s: float
    reference_angle_rad: float
    reference_velocity_rad_per_s: float
    stiffness_nm_per_rad: float
    damping_nm_s_per_rad: float
    desired_torque_nm: float
    measured_torque_nm: float
    deflection_rad: float
    motor_velocity_command_rpm: float
    motor_velocity_rpm: float
    current_a: float
    period_us: float
    compute_us: float
    overrun: bool
    limit_flags: int  # bitmask of safety limits active this tick (see controller.safety)
    fault: str  # fault code, "" when none

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    def to_row(self) -> tuple[Any, ...]:
        # attrgetter, not dataclasses.astuple: astuple deep-copies every field (about 50x slower)
        row: tuple[Any, ...] = _ROW(self)
        return row

    @classmethod
    def from_row(cls, row: list[Any] | tuple[Any, ...]) -> TelemetrySample:
        return cls(*row)


_ROW = attrgetter(*TelemetrySample.field_names())

@dataclass(frozen=True, slots=True)
class Reply:
    """The controller's answer to one command: accepted or refused, why, and any result data."""

    ok: bool
    reason: str = ""  # empty when accepted; otherwise in words a clinician can read
    data: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def accept(cls, **data: Any) -> Reply:
        return cls(True, "", dict(data))

    @classmethod
    def refuse(cls, reason: str, **data: Any) -> Reply:
        return cls(False, reason, dict(data))
