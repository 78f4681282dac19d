"""The PDF report's words: metric labels with units, event and fault names, mode names.

The console's screens carry the same wording (frontend/src/screens/SessionReview.tsx,
frontend/src/live/faultWords.ts); the report is read by people without the console, so it names
everything itself and never prints a raw key or code without a name beside it.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from controller.contract.enums import FaultCode


@dataclass(frozen=True)
class MetricLine:
    label: str
    show: Callable[[dict[str, Any]], str]


def number(value: Any, unit: str, digits: int = 1) -> str:
    """A figure with its unit; a missing one as a dash."""
    if value is None:
        return "-"
    text = f"{float(value):.{digits}f}"
    return f"{text}{unit}" if unit in {"°", "%"} else f"{text} {unit}"


def duration(seconds: float | None) -> str:
    if seconds is None:
        return "-"
    minutes, rest = divmod(round(seconds), 60)
    return f"{minutes} min {rest} s" if minutes else f"{rest} s"


def session_time(seconds: float) -> str:
    """Time since the session's start as a clock reads it: 0:07, 12:45 (negative before Start)."""
    sign = "-" if seconds < 0 else ""
    whole = int(abs(seconds))
    return f"{sign}{whole // 60}:{whole % 60:02d}"


METRICS: tuple[MetricLine, ...] = (
    MetricLine("Duration", lambda m: duration(m.get("duration_s"))),
    MetricLine("Gait cycles", lambda m: str(m.get("gait_cycles", "-"))),
    MetricLine("Cadence", lambda m: number(m.get("cadence_steps_per_min"), "steps/min", 0)),
    MetricLine(
        "Knee range of motion",
        lambda m: f"{number(m.get('knee_rom_deg'), '°')} "
        f"({number(m.get('knee_min_deg'), '°')} to {number(m.get('knee_max_deg'), '°')})",
    ),
    MetricLine("Torque tracking error (rms)", lambda m: number(m.get("rms_torque_error_nm"), "N·m", 2)),
    MetricLine("Mean stiffness", lambda m: number(m.get("mean_stiffness_nm_per_rad"), "N·m/rad", 0)),
    MetricLine(
        "Work by the orthosis",
        lambda m: f"{number(m.get('assistance_work_positive_j'), 'J')} positive, "
        f"{number(m.get('assistance_work_net_j'), 'J')} net",
    ),
    MetricLine(
        "Control loop",
        lambda m: f"{number(m.get('loop_period_mean_us'), 'µs', 0)} mean period, "
        f"{number(m.get('loop_jitter_us'), 'µs', 0)} jitter, {m.get('overruns', '-')} overruns",
    ),
    MetricLine("Samples recorded", lambda m: str(m.get("sample_count", "-"))),
)

MODES: dict[str, str] = {
    "transparent": "Transparent walking",
    "torque_tracking": "Torque test",
    "fixed_impedance": "Fixed impedance",
    "variable_impedance": "Variable impedance (schedule)",
    "position_hold": "Hold position",
}

CONTROLLERS: dict[str, str] = {"hinf": "H-infinity", "pi": "PI", "dob": "Disturbance observer"}

EVENTS: dict[str, str] = {
    "start": "Started",
    "pause": "Paused",
    "resume": "Resumed",
    "stop": "Finished",
    "estop": "Emergency stop",
    "fault": "Protective stop",
    "schedule_change": "Impedance changed",
    "mode_change": "Mode changed",
    "note": "Note",
    "command": "Controller command",
}

FAULTS: dict[FaultCode, str] = {
    FaultCode.TORQUE_LIMIT: "Knee torque passed the trip level",
    FaultCode.KNEE_OUT_OF_PATIENT_RANGE: "The knee left the range set for this patient",
    FaultCode.KNEE_OUT_OF_DEVICE_RANGE: "The knee angle reading is outside what the orthosis can reach",
    FaultCode.KNEE_VELOCITY_LIMIT: "The knee moved faster than allowed",
    FaultCode.DEFLECTION_IMPLAUSIBLE: "The spring is bent further than it can be",
    FaultCode.SPRING_TORQUE_MISMATCH: "The spring and the motor disagree about the torque",
    FaultCode.MOTOR_ENCODER_FROZEN: "The motor position sensor stopped changing",
    FaultCode.OUTPUT_ENCODER_FROZEN: "The knee angle sensor stopped changing",
    FaultCode.MOTOR_ENCODER_JUMP: "The motor position sensor jumped",
    FaultCode.OUTPUT_ENCODER_JUMP: "The knee angle sensor jumped",
    FaultCode.LOOP_OVERRUN: "The controller fell behind its timing",
    FaultCode.FEEDBACK_STALE: "The drive's answers arrived late",
    FaultCode.DRIVE_HEARTBEAT_LOST: "The drive stopped answering",
    FaultCode.DRIVE_EMCY: "The drive reported a fault of its own",
    FaultCode.DRIVE_NOT_VERIFIED: "The drive's settings could not be confirmed",
    FaultCode.CALIBRATION_LOST: "The spring calibration is no longer loaded",
    FaultCode.CONSOLE_LOST: "The console stopped answering the orthosis",
    FaultCode.BACKEND_LOST: "The recording server stopped answering the orthosis",
    FaultCode.NON_FINITE: "The controller computed an invalid value",
    FaultCode.EMERGENCY_STOP: "STOP was pressed",
}

REFERENCES: dict[str, str] = {"trajectory": "normal gait", "equilibrium": "fixed angle"}


def fault_name(code: str) -> str:
    try:
        return FAULTS[FaultCode(code)]
    except ValueError:
        return "The orthosis stopped itself for safety"


def event_text(kind: str, detail: dict[str, Any]) -> str:
    """What happened, in words; a fault's code follows in brackets for the engineer."""
    if isinstance(detail.get("text"), str):
        return str(detail["text"])
    if kind == "fault" and isinstance(detail.get("code"), str):
        return f"{fault_name(detail['code'])} (code {detail['code']})"
    if kind == "mode_change" and isinstance(detail.get("mode"), str):
        return MODES.get(str(detail["mode"]), str(detail["mode"]))
    if isinstance(detail.get("stiffness_scale_percent"), int | float):
        return f"stiffness {detail['stiffness_scale_percent']:g} % of the schedule"
    if isinstance(detail.get("stiffness_nm_per_rad"), int | float):
        return (
            f"stiffness {number(detail['stiffness_nm_per_rad'], 'N·m/rad', 0)}, "
            f"damping {number(detail.get('damping_nm_s_per_rad', 0.0), 'N·m·s/rad')}"
        )
    if isinstance(detail.get("reason"), str):
        return str(detail["reason"])
    return ""


ASSESSMENTS: dict[str, str] = {
    "range_of_motion": "Range of motion",
    "passive_stiffness": "Range of motion and passive stiffness",
    "velocity_resistance": "Range, stiffness and resistance to fast stretch",
}


def report_date(unix_s: float | None) -> str:
    """A day as the report prints it (UTC, as the session's start)."""
    if unix_s is None:
        return "-"
    return dt.datetime.fromtimestamp(unix_s, dt.UTC).strftime("%Y-%m-%d")


def percent_span(start: float, end: float) -> str:
    return f"{start:g}-{end:g} %"
