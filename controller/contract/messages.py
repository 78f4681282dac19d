"""Messages on the controller link: the commands, the reply and the telemetry sample.

Telemetry samples travel as msgpack arrays in the order of `TelemetrySample` fields, so a sample
costs about 150 bytes; the backend rebuilds them with `TelemetrySample.from_row`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from enum import StrEnum
from operator import attrgetter
from types import MappingProxyType
from typing import Any

from controller.contract.errors import ConfigurationError


def _unit(unit: str) -> Any:
    return field(metadata={"unit": unit})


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
    """One control tick, everything a clinician or an engineer may want to see or export.

    Each field is a channel; its unit (SI, EPOS velocities in rpm at the motor shaft) is in
    `TELEMETRY_UNITS`.
    """

    seq: int = _unit("1")
    t_s: float = _unit("s")  # controller clock since start
    unix_time_s: float = _unit("s")
    drive_state: str = _unit("")  # CiA 402 state name
    mode: str = _unit("")  # ControlMode value
    torque_controller: str = _unit("")  # TorqueControllerKind value
    gait_phase: str = _unit("")  # GaitPhase value or "" outside walking
    gait_progress: float = _unit("1")  # 0..1 within the gait cycle
    knee_angle_rad: float = _unit("rad")
    knee_velocity_rad_per_s: float = _unit("rad/s")
    reference_angle_rad: float = _unit("rad")
    reference_velocity_rad_per_s: float = _unit("rad/s")
    stiffness_nm_per_rad: float = _unit("N m/rad")
    damping_nm_s_per_rad: float = _unit("N m s/rad")
    desired_torque_nm: float = _unit("N m")
    measured_torque_nm: float = _unit("N m")
    deflection_rad: float = _unit("rad")
    motor_velocity_command_rpm: float = _unit("rpm")
    motor_velocity_rpm: float = _unit("rpm")
    current_a: float = _unit("A")
    period_us: float = _unit("us")
    compute_us: float = _unit("us")
    overrun: bool = _unit("1")
    limit_flags: int = _unit("1")  # bitmask of safety limits active this tick (see controller.safety)
    fault: str = _unit("")  # fault code, "" when none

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

#: The unit of each telemetry channel ("" for text, "1" for counts and ratios).
TELEMETRY_UNITS: Mapping[str, str] = MappingProxyType(
    {f.name: f.metadata["unit"] for f in fields(TelemetrySample)}
)


def channels(*names: str) -> tuple[str, ...]:
    """`names`, each checked to be a telemetry channel (a consumer's selection, refused at import)."""
    unknown = [n for n in names if n not in TELEMETRY_UNITS]
    if unknown:
        raise ConfigurationError(f"not telemetry channels: {', '.join(unknown)}")
    return names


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
