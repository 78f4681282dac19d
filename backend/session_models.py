"""The therapy session's API shapes: what a client sends and what it gets back, and the session's
states and event kinds."""

from __future__ import annotations

import json
from enum import StrEnum
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, StrictFloat, TypeAdapter

from backend.context import INT64_MAX
from backend.schedules import DAMPING_MAX_NM_S_PER_RAD, STIFFNESS_MAX_NM_PER_RAD
from backend.text_fields import FreeText, JsonInt, OneLine
from backend.torque_signal import TorqueSignalIn
from controller.contract.enums import ControlMode, DeviceKind, GaitTiming, TorqueControllerKind


class SessionState(StrEnum):
    CREATED = "created"
    RUNNING = "running"
    PAUSED = "paused"
    STOPPED = "stopped"
    ABORTED = "aborted"  # ended by an emergency stop or a crash


class EventKind(StrEnum):
    START = "start"
    PAUSE = "pause"
    RESUME = "resume"
    STOP = "stop"
    ESTOP = "estop"
    FAULT = "fault"
    SCHEDULE_CHANGE = "schedule_change"
    MODE_CHANGE = "mode_change"
    NOTE = "note"
    COMMAND = "command"  # a command sent to the controller: arguments and answer


class SessionCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    patient_id: JsonInt = Field(ge=1, le=INT64_MAX)
    schedule_version_id: JsonInt | None = Field(default=None, ge=1, le=INT64_MAX)
    mode: ControlMode
    torque_controller: TorqueControllerKind = TorqueControllerKind.HINF
    device: DeviceKind
    device_serial: OneLine = Field(default="", max_length=64)
    #: Required for mode torque_tracking, refused for every other mode.
    signal: TorqueSignalIn | None = None
    #: Variable impedance: the gait progress from the reference's clock (the orthosis leads, CEP 2015
    #: sec. 5.2) or estimated from the knee (the patient leads). Other modes take the default only.
    gait_timing: GaitTiming = GaitTiming.TRAJECTORY


class SessionOut(BaseModel):
    id: int
    patient_id: int
    schedule_version_id: int | None
    mode: ControlMode
    torque_controller: TorqueControllerKind
    device: DeviceKind
    device_serial: str
    state: SessionState
    created_by: int
    created_at_unix_s: float
    started_at_unix_s: float | None
    stopped_at_unix_s: float | None
    first_seq: int | None
    last_seq: int | None
    sample_count: int
    recording_complete: bool | None
    incomplete_reason: str
    signal: TorqueSignalIn | None = None
    gait_timing: GaitTiming = GaitTiming.TRAJECTORY


_SIGNAL = TypeAdapter(TorqueSignalIn)


class ImpedanceChange(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    stiffness_nm_per_rad: StrictFloat = Field(ge=0.0, le=STIFFNESS_MAX_NM_PER_RAD)
    damping_nm_s_per_rad: StrictFloat = Field(ge=0.0, le=DAMPING_MAX_NM_S_PER_RAD)


class NoteIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    text: FreeText = Field(min_length=1, max_length=4000)


class EstopIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    reason: OneLine = Field(default="emergency stop from the console", max_length=200)


class EventOut(BaseModel):
    id: int
    session_id: int
    at_unix_s: float
    kind: EventKind
    detail: dict[str, Any]
    account_id: int | None


def session_out(row: dict[str, Any]) -> SessionOut:
    complete = row["recording_complete"]
    return SessionOut(
        id=row["id"],
        patient_id=row["patient_id"],
        schedule_version_id=row["schedule_version_id"],
        mode=ControlMode(row["mode"]),
        torque_controller=TorqueControllerKind(row["torque_controller"]),
        device=DeviceKind(row["device_kind"]),
        device_serial=row["device_serial"],
        state=SessionState(row["state"]),
        created_by=row["created_by"],
        created_at_unix_s=row["created_at_unix_s"],
        started_at_unix_s=row["started_at_unix_s"],
        stopped_at_unix_s=row["stopped_at_unix_s"],
        first_seq=row["first_seq"],
        last_seq=row["last_seq"],
        sample_count=row["sample_count"],
        recording_complete=None if complete is None else bool(complete),
        incomplete_reason=row["incomplete_reason"],
        signal=_SIGNAL.validate_json(row["torque_signal_json"]) if row["torque_signal_json"] else None,
        gait_timing=GaitTiming(row["gait_timing"]),
    )


def event_out(row: dict[str, Any]) -> EventOut:
    return EventOut(
        id=row["id"],
        session_id=row["session_id"],
        at_unix_s=row["at_unix_s"],
        kind=EventKind(row["kind"]),
        detail=json.loads(row["detail_json"]),
        account_id=row["account_id"],
    )
