"""The device screen: status, connect, enable, disable, emergency stop, fault reset, calibration,
and the simulator's patient behaviours and faults (through the `genu sim` control endpoint named by
GENU_SIM_CONTROL_ENDPOINT). Which device it is, simulated or real, is what the controller reports
from the drive's identity (controller/device/identity.py), never what a client says. Trainees may
drive the simulated device only, and never during another user's session."""

from __future__ import annotations

from collections.abc import Callable
from enum import StrEnum
from typing import Any, Literal, TypeVar

from fastapi import APIRouter, HTTPException
from pydantic import BaseModel, ConfigDict, Field, StrictBool, StrictFloat

from backend.context import (
    AnyUser,
    CareUser,
    Role,
    Services,
    Svc,
    User,
)
from backend.controller_session import (
    DEVICE_SESSION,
    close_on_controller,
    device_screen_session,
    open_therapy_session,
)
from backend.replies import CommandOut, OkOut
from backend.session_models import EstopIn
from backend.session_service import command, emergency_stop
from controller.contract.enums import (
    DeviceKind,
    DriveState,
    FaultCode,
    PatientBehaviour,
    SimFault,
    fixture_patient,
)
from controller.contract.errors import CommandRejected, DriveTimeout
from controller.contract.messages import CommandKind
from controller.device.sim_control import SimControlClient

T = TypeVar("T")

router = APIRouter(tags=["device"])

#: Fields the backend fills itself; the rest come from the controller's STATUS reply.
_OWN_FIELDS = frozenset({"connected", "controller_alive", "device_kind"})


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
    #: The simulator's patients take no parameters yet; anything sent here is refused, not ignored.
    params: dict[str, StrictFloat] = Field(default_factory=dict, max_length=0)


class SimFaultIn(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    fault: SimFault
    active: StrictBool
    #: As SimFault documents (drop probability, delay in s, jump in counts); the simulator checks it.
    value: StrictFloat | None = Field(default=None, ge=0.0, le=1e6)


class DesignCheckOut(BaseModel):
    """The controller's design check of its torque loop (controller/safety/design_gate.py): ENABLE
    is refused unless it passed. Margins are None where the loop never crosses."""

    state: Literal["running", "passed", "failed"]
    controller: str
    loop_rate_hz: float | None = None
    delay_samples: int | None = None
    stable: bool | None = None
    gain_margin_db: float | None = None
    phase_margin_deg: float | None = None
    crossover_hz: float | None = None
    spectral_radius: float | None = None
    bandwidth_hz: float | None = None
    min_gain_margin_db: float | None = None
    min_phase_margin_deg: float | None = None
    reason: str = ""


class DeviceStatus(BaseModel):
    """GET /api/device/status, and the live socket's {"type": "status"} messages; the defaults are
    the status without an answering controller."""

    # Every field is always sent: required in the response schema despite its default.
    model_config = ConfigDict(json_schema_serialization_defaults_required=True)

    connected: bool = False
    device_kind: DeviceKind | None = None
    drive_state: str = ""
    safety_state: str = ""
    mode: str = ""
    torque_controller: str = ""
    fault: str = ""
    fault_reason: str = ""
    enabled: bool = False
    calibrated: bool = False
    controller_alive: bool = False
    loop_rate_hz: float = 0.0
    torque_limit_nm: float | None = None
    design_check: DesignCheckOut | None = None


STATUS_FIELDS: dict[str, Any] = {name: f.default for name, f in DeviceStatus.model_fields.items()}


class CalibrationOut(BaseModel):
    calibrated: bool
    #: The controller's calibration state (procedure, progress, fixture asked for, results).
    calibration: dict[str, Any]


class CalibrationConfirmOut(BaseModel):
    ok: bool
    calibration: dict[str, Any]


class SimStatusOut(BaseModel):
    """The simulated EPOS node (controller/device/sim_node.py SimStatus)."""

    nmt_state: str
    drive_state: str
    power_stage_on: bool
    error_code: int
    error_name: str
    faults_injected: list[str]
    velocity_demand_rpm: float
    motor_velocity_rpm: float
    motor_position_counts: int
    output_position_counts: int
    current_a: float
    heartbeat_consumer_ok: bool
    sim_time_s: float
    #: The simulated patient's behaviour (controller.modes.PatientBehaviour); "" for an imposed motion.
    patient_behaviour: str = ""


class BehaviourOut(BaseModel):
    ok: bool
    behaviour: PatientBehaviour


class SimFaultsOut(BaseModel):
    ok: bool
    faults_injected: list[str]


def device_status(svc: Services) -> dict[str, Any]:
    """STATUS from the controller (drive and safety state, fault, calibration, loop rate, limits, and
    the device kind it reads from the drive's identity)."""
    status = dict(STATUS_FIELDS)
    lost = svc.extras.get("controller_lost")
    if lost:  # on every screen until the clinician resets it (backend/controller_watch.py)
        status |= {"fault": "controller_lost", "fault_reason": str(lost)}
    if svc.link is None:
        return status
    reply = svc.link.request(CommandKind.STATUS, None, timeout_s=svc.settings.controller_timeout_s)
    if not reply.ok:
        return status if lost else status | {"fault_reason": reply.reason}
    status |= {k: reply.data[k] for k in STATUS_FIELDS if k in reply.data and k not in _OWN_FIELDS}
    status["device_kind"] = reply.data.get("device_kind")
    if lost and not status["fault"]:
        status |= {"fault": "controller_lost", "fault_reason": str(lost)}
    if not status["fault"] and status.get("drive_state") == DriveState.FAULT:
        # The drive's own fault, which the controller's supervisor has not latched: the controller
        # refuses to move until it is reset, so the screens show it with its reset (once its fault
        # reaction is over: a reset before that is not taken).
        reason = (
            "the drive reports a fault the controller did not see (drive state fault); "
            "check the drive, then Reset"
        )
        status |= {"fault": FaultCode.DRIVE_EMCY.value, "fault_reason": reason}
    status["connected"] = True
    status["controller_alive"] = True
    if status["device_kind"] not in {k.value for k in DeviceKind}:
        status["device_kind"] = None  # a device this backend does not know is not claimed as one
    return status


def _device_kind(svc: Services) -> DeviceKind | None:
    kind = device_status(svc).get("device_kind")
    return DeviceKind(kind) if kind else None


def _may_drive(svc: Services, user: User) -> None:
    if user.role is not Role.TRAINEE:
        return
    # The simulated orthosis needs no Connect for a trainee: whatever the controller drives decides.
    kind = _device_kind(svc)
    if kind is None:
        raise HTTPException(
            status_code=503,
            detail="the simulated orthosis is not connected yet: wait until the header shows"
            " 'Simulated', then try again",
        )
    if kind is not DeviceKind.SIMULATED:
        raise HTTPException(
            status_code=403,
            detail="trainees practise on the simulated orthosis only, and this console drives a real one",
        )
    running = open_therapy_session(svc)
    if running is not None:
        owner = svc.store.query_one("SELECT created_by FROM sessions WHERE id = ?", (running,))
        if owner is not None and owner["created_by"] != user.id:
            raise HTTPException(status_code=403, detail=f"session {running} of another user is open")


def _take_device(svc: Services, user: User) -> None:
    """May this user act on the device, and in which controller session (the therapy session's, else
    the device screen's)."""
    _may_drive(svc, user)
    if svc.link is None:
        raise HTTPException(status_code=503, detail="controller not connected")
    opened = device_screen_session(svc, user)
    if not opened.ok:
        raise HTTPException(status_code=409, detail=f"controller refused open_session: {opened.reason}")


@router.get("/api/device/status")
def get_status(user: AnyUser, svc: Svc) -> DeviceStatus:
    return DeviceStatus.model_validate(device_status(svc))


@router.post("/api/device/connect")
def connect(body: ConnectIn, user: CareUser, svc: Svc) -> DeviceStatus:
    """Check that the controller drives the device the console expects; nothing is claimed."""
    if user.role is Role.TRAINEE and body.device is not DeviceKind.SIMULATED:
        raise HTTPException(status_code=403, detail="trainees may only use the simulated device")
    status = device_status(svc)
    if not status["connected"]:
        raise HTTPException(status_code=503, detail="controller not connected")
    if status["device_kind"] != body.device.value:
        said = status["device_kind"] or "an unidentified"
        raise HTTPException(status_code=409, detail=f"the controller drives the {said} device")
    svc.audit_now(user, f"device.connect.{body.device.value}", "device", None)
    return DeviceStatus.model_validate(status)


def _simple(kind: CommandKind, action: str, args: dict[str, Any] | None = None):  # type: ignore[no-untyped-def]
    def endpoint(user: CareUser, svc: Svc) -> CommandOut:
        session_id = open_therapy_session(svc)
        if kind is CommandKind.ENABLE and session_id is not None:
            _may_drive(svc, user)
            # It would move the session's therapy while the session says paused, with no record of
            # a resume: the session's own Resume does that.
            raise HTTPException(
                status_code=409, detail=f"session {session_id} is open: resume it from its live screen"
            )
        if kind is CommandKind.DISABLE:
            _may_drive(svc, user)  # a stop needs no controller session
        else:
            _take_device(svc, user)
        reply = command(svc, kind, args, user=user)
        if kind is CommandKind.DISABLE and session_id is None:
            close_on_controller(svc, user, DEVICE_SESSION)  # ignored when none is open
        if kind is CommandKind.RESET_FAULT:
            svc.extras.pop("controller_lost", None)  # the clinician has seen and reset the loss
        svc.audit_now(user, action, "device", None)
        return CommandOut(ok=True, data=dict(reply.data))

    return endpoint


router.add_api_route("/api/device/enable", _simple(CommandKind.ENABLE, "device.enable"), methods=["POST"])
router.add_api_route("/api/device/disable", _simple(CommandKind.DISABLE, "device.disable"), methods=["POST"])
router.add_api_route(
    "/api/device/reset-fault", _simple(CommandKind.RESET_FAULT, "device.reset_fault"), methods=["POST"]
)


@router.post("/api/device/estop")
def estop(user: AnyUser, svc: Svc, body: EstopIn | None = None) -> OkOut:
    """Every logged-in user may stop the device, from every screen, with or without a session."""
    reply = emergency_stop(svc, user, body.reason if body else "emergency stop from the console")
    if not reply.ok:
        raise HTTPException(
            status_code=503, detail=f"emergency stop not confirmed by the controller: {reply.reason}"
        )
    return OkOut(ok=True)


@router.post("/api/device/calibrate")
def calibrate(body: CalibrateIn, user: CareUser, svc: Svc) -> CommandOut:
    _take_device(svc, user)
    reply = command(svc, CommandKind.CALIBRATE, {"procedure": body.procedure.value}, user=user)
    svc.audit_now(user, f"device.calibrate.{body.procedure.value}", "device", None)
    return CommandOut(ok=True, data=dict(reply.data))


@router.get("/api/device/calibration")
def calibration(user: CareUser, svc: Svc) -> CalibrationOut:
    reply = command(svc, CommandKind.STATUS)
    found = reply.data.get("calibration", {})
    return CalibrationOut(
        calibrated=bool(reply.data.get("calibrated", False)),
        calibration=dict(found) if isinstance(found, dict) else {},
    )


@router.post("/api/device/calibration/confirm")
def confirm_calibration_fixture(user: CareUser, svc: Svc) -> CalibrationConfirmOut:
    """The knee is free (or clamped) as the running calibration asks; on the simulator the simulated
    patient provides that fixture first, as for the characterization tests (backend/characterization.py)."""
    _take_device(svc, user)
    found = command(svc, CommandKind.STATUS).data.get("calibration", {})
    pending = str(found.get("fixture", "")) if isinstance(found, dict) else ""
    if not pending:
        raise HTTPException(status_code=409, detail="no calibration is waiting for a knee fixture")
    if _device_kind(svc) is DeviceKind.SIMULATED:
        behaviour = fixture_patient(pending)
        if behaviour is None:
            raise HTTPException(
                status_code=409, detail=f"fixture {pending}: the simulated patient cannot provide it"
            )
        sim = _simulator(svc, user)
        latest = svc.hub.latest() if svc.hub is not None else None
        if behaviour is PatientBehaviour.COMPLIANT and latest is not None:
            # A free knee is a relaxed shank hanging where it is (posture first, then the relaxed
            # leg): no gravity torque on the spring when the procedure starts to turn the motor.
            knee_rad = latest.knee_angle_rad
            _sim_call(lambda: sim.set_thigh_angle(knee_rad))
        _sim_call(lambda: sim.set_behaviour(behaviour))
    reply = command(svc, CommandKind.CALIBRATE, {"confirm": True}, user=user)
    svc.audit_now(user, f"device.calibrate.fixture.{pending}", "device", None)
    confirmed = reply.data.get("calibration", {})
    return CalibrationConfirmOut(ok=True, calibration=dict(confirmed) if isinstance(confirmed, dict) else {})


def _simulator(svc: Services, user: User) -> SimControlClient:
    _may_drive(svc, user)
    endpoint = svc.settings.sim_control_endpoint
    if not endpoint:
        raise HTTPException(
            status_code=409,
            detail="no simulator attached: start `genu sim` and set GENU_SIM_CONTROL_ENDPOINT to its"
            " control endpoint",
        )
    return SimControlClient(endpoint, timeout_s=svc.settings.controller_timeout_s)


def _sim_call(call: Callable[[], T]) -> T:
    """A simulator refusal is the client's bad input (422 naming the field); silence is a 503."""
    try:
        return call()
    except CommandRejected as exc:
        field = exc.field or "body"
        raise HTTPException(
            status_code=422,
            detail=[{"loc": ["body", *field.split(".")], "type": "rejected", "msg": exc.reason}],
        ) from exc
    except DriveTimeout as exc:
        raise HTTPException(status_code=503, detail=str(exc)) from exc


@router.get("/api/sim/behaviours")
def behaviours(user: CareUser) -> list[str]:
    """The simulated patients a trainee can choose (CEP 2015 sec. 5: walking, resisting, ...)."""
    return [b.value for b in PatientBehaviour]


@router.get("/api/sim/faults")
def faults(user: CareUser) -> list[str]:
    return [f.value for f in SimFault]


@router.get("/api/sim/status")
def sim_status(user: CareUser, svc: Svc) -> SimStatusOut:
    sim = _simulator(svc, user)
    return SimStatusOut.model_validate(_sim_call(sim.status))


@router.post("/api/sim/behaviour")
def set_behaviour(body: BehaviourIn, user: CareUser, svc: Svc) -> BehaviourOut:
    sim = _simulator(svc, user)
    _sim_call(lambda: sim.set_behaviour(body.behaviour))
    svc.audit_now(user, f"sim.behaviour.{body.behaviour.value}", "device", None)
    return BehaviourOut(ok=True, behaviour=body.behaviour)


@router.post("/api/sim/faults")
def set_fault(body: SimFaultIn, user: CareUser, svc: Svc) -> SimFaultsOut:
    sim = _simulator(svc, user)
    if body.active:
        _sim_call(lambda: sim.inject(body.fault, body.value))
    else:
        _sim_call(lambda: sim.clear(body.fault))
    svc.audit_now(user, f"sim.fault.{body.fault.value}.{'on' if body.active else 'off'}", "device", None)
    status = _sim_call(sim.status)
    return SimFaultsOut(ok=True, faults_injected=list(status.get("faults_injected", ())))
