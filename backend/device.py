"""The device screen: status, connect, enable, disable, emergency stop, fault reset, calibration,
and the simulator's patient behaviours. Trainees may drive the simulated device only."""

from __future__ import annotations

from enum import StrEnum
from typing import Any

from fastapi import APIRouter, HTTPException
from pydantic import BaseModel, ConfigDict, Field

from backend.context import (
    AnyUser,
    CareUser,
    Role,
    Services,
    Svc,
    User,
)
from backend.sessions import EstopIn, command, emergency_stop
from controller.link.messages import CommandKind
from controller.modes import DeviceKind, PatientBehaviour

router = APIRouter(tags=["device"])

STATUS_FIELDS: dict[str, Any] = {
    "connected": False,
    "device_kind": None,
    "drive_state": "",
    "mode": "",
    "fault": "",
    "fault_reason": "",
    "enabled": False,
    "calibrated": False,
    "controller_alive": False,
    "loop_rate_hz": 0.0,
}


class CalibrationProcedure(StrEnum):
    BACKLASH = "backlash"  # CEP 2015 sec. 3: move until the output encoder moves one pulse, both ways
    SPRING = "spring"  # CEP 2015 Fig. 7: stiffness from position steps, loading and unloading


class ConnectIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    device: DeviceKind


class CalibrateIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    procedure: CalibrationProcedure


class BehaviourIn(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    behaviour: PatientBehaviour
    params: dict[str, float] = Field(default_factory=dict)


class SimFaultIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    fault: str = Field(min_length=1, max_length=64)
    active: bool


def device_status(svc: Services) -> dict[str, Any]:
    status = dict(STATUS_FIELDS)
    if svc.link is None:
        return status
    reply = svc.link.request(CommandKind.STATUS, None, timeout_s=svc.settings.controller_timeout_s)
    if not reply.ok:
        return status | {"fault_reason": reply.reason}
    status |= {k: reply.data[k] for k in STATUS_FIELDS if k in reply.data}
    status["connected"] = True
    status["controller_alive"] = True
    return status


def _device_kind(svc: Services) -> DeviceKind | None:
    kind = device_status(svc).get("device_kind") or svc.extras.get("device_kind")
    return DeviceKind(kind) if kind else None


def _may_drive(svc: Services, user: User) -> None:
    if user.role is Role.TRAINEE and _device_kind(svc) is not DeviceKind.SIMULATED:
        raise HTTPException(status_code=403, detail="trainees may only drive the simulated device")


@router.get("/api/device/status")
def get_status(user: AnyUser, svc: Svc) -> dict[str, Any]:
    return device_status(svc)


@router.post("/api/device/connect")
def connect(body: ConnectIn, user: CareUser, svc: Svc) -> dict[str, Any]:
    if user.role is Role.TRAINEE and body.device is not DeviceKind.SIMULATED:
        raise HTTPException(status_code=403, detail="trainees may only use the simulated device")
    status = device_status(svc)
    if not status["connected"]:
        raise HTTPException(status_code=503, detail="controller not connected")
    if status["device_kind"] not in (None, body.device.value):
        raise HTTPException(
            status_code=409, detail=f"the controller drives the {status['device_kind']} device"
        )
    svc.extras["device_kind"] = body.device.value
    svc.audit_now(user, f"device.connect.{body.device.value}", "device", None)
    return status | {"device_kind": body.device.value}


def _simple(kind: CommandKind, action: str, args: dict[str, Any] | None = None):  # type: ignore[no-untyped-def]
    def endpoint(user: CareUser, svc: Svc) -> dict[str, Any]:
        _may_drive(svc, user)
        reply = command(svc, kind, args)
        svc.audit_now(user, action, "device", None)
        return {"ok": True, "data": dict(reply.data)}

    return endpoint


router.add_api_route("/api/device/enable", _simple(CommandKind.ENABLE, "device.enable"), methods=["POST"])
router.add_api_route("/api/device/disable", _simple(CommandKind.DISABLE, "device.disable"), methods=["POST"])
router.add_api_route(
    "/api/device/reset-fault", _simple(CommandKind.RESET_FAULT, "device.reset_fault"), methods=["POST"]
)


@router.post("/api/device/estop")
def estop(user: AnyUser, svc: Svc, body: EstopIn | None = None) -> dict[str, Any]:
    """Every logged-in user may stop the device, from every screen, with or without a session."""
    reply = emergency_stop(svc, user, body.reason if body else "emergency stop from the console")
    if not reply.ok:
        raise HTTPException(
            status_code=503, detail=f"emergency stop not confirmed by the controller: {reply.reason}"
        )
    return {"ok": True}


@router.post("/api/device/calibrate")
def calibrate(body: CalibrateIn, user: CareUser, svc: Svc) -> dict[str, Any]:
    _may_drive(svc, user)
    reply = command(svc, CommandKind.CALIBRATE, {"procedure": body.procedure.value})
    svc.audit_now(user, f"device.calibrate.{body.procedure.value}", "device", None)
    return {"ok": True, "data": dict(reply.data)}


@router.get("/api/device/calibration")
def calibration(user: CareUser, svc: Svc) -> dict[str, Any]:
    reply = command(svc, CommandKind.STATUS)
    found = reply.data.get("calibration", {})
    return {
        "calibrated": bool(reply.data.get("calibrated", False)),
        "calibration": dict(found) if isinstance(found, dict) else {},
    }


@router.get("/api/sim/behaviours")
def behaviours(user: CareUser) -> list[str]:
    return [b.value for b in PatientBehaviour]


_NO_SIM_COMMAND = (
    "the controller link has no simulator command yet (CommandKind lacks one); "
    "choose the behaviour when starting the simulator"
)


@router.post("/api/sim/behaviour", status_code=501)
def set_behaviour(body: BehaviourIn, user: CareUser) -> dict[str, Any]:
    raise HTTPException(status_code=501, detail=_NO_SIM_COMMAND)


@router.post("/api/sim/faults", status_code=501)
def set_fault(body: SimFaultIn, user: CareUser) -> dict[str, Any]:
    raise HTTPException(status_code=501, detail=_NO_SIM_COMMAND)
