"""The engineer's characterization tests on the running controller (START_TEST): torque bandwidth
(CEP 2015 Fig. 14), damping and stiffness control (Fig. 16, Table 5) and the motor impedance test
(Kong 2009 Table III). Start one, follow its progress, confirm the knee fixture it asks for, fetch
its result. On the simulated device the fixture is provided by the simulated patient before the
confirmation is sent (held, relaxed, or driven along the test's imposed motion), as the clinician
would clamp, free or move the knee with a rig on the real one. Trainees may
run tests on the simulated device only (as for calibration, backend/device.py)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal

from fastapi import APIRouter, HTTPException
from pydantic import BaseModel, ConfigDict, Field, StrictFloat, ValidationError

from backend.context import CareUser, Svc
from backend.device import _device_kind, _sim_call, _simulator, _take_device
from backend.session_service import command
from backend.text_fields import JsonInt
from controller.contract.enums import CharacterizationTest, DeviceKind, TestState, fixture_patient
from controller.contract.errors import ConfigurationError
from controller.contract.limits import LIMITS
from controller.contract.messages import CommandKind
from controller.contract.motion import ImposedMotion, motion_from_wire

router = APIRouter(tags=["characterization"])


def _imposed_motion(wire: object, pending: str) -> ImposedMotion:
    """The motion the controller asks for (STATUS characterization.fixture_motion), re-checked."""
    try:
        if not isinstance(wire, dict):
            raise ConfigurationError("the controller did not say which motion to impose")
        return motion_from_wire(wire)
    except ConfigurationError as exc:
        raise HTTPException(status_code=409, detail=f"fixture {pending}: {exc}") from exc


class TestIn(BaseModel):
    """What the test needs; omitted values are the paper's protocol. The controller checks again."""

    __test__ = False
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    test: CharacterizationTest
    # torque chirp amplitude
    amplitude_nm: StrictFloat | None = Field(default=None, ge=0.1, le=LIMITS.torque_amplitude_nm.high)
    stop_hz: StrictFloat | None = Field(default=None, ge=0.5, le=200.0)  # top of the sweep
    sweep_s: StrictFloat | None = Field(default=None, ge=1.0, le=120.0)  # one up-and-down sweep
    repetitions: JsonInt | None = Field(default=None, ge=1, le=10)
    # damping or stiffness under test
    gain: StrictFloat | None = Field(default=None, gt=0.0, le=LIMITS.characterization_gain.high)
    amplitude_rad: StrictFloat | None = Field(default=None, ge=0.01, le=0.3)  # imposed oscillation


class CharacterizationStatus(BaseModel):
    """The controller's test state (STATUS characterization)."""

    #: The running or last test; "" before the first one.
    test: CharacterizationTest | Literal[""]
    state: TestState
    progress: float = Field(ge=0.0, le=1.0)
    message: str
    #: The knee fixture the test waits for ("held", "free" or an imposed motion's name), or "".
    fixture: str
    #: The motion to impose for that fixture, when it is one (kind, amplitude, frequency...).
    fixture_motion: dict[str, Any] | None = None
    #: Tests with a result on this controller.
    results: list[CharacterizationTest]


class CharacterizationReply(BaseModel):
    ok: bool
    characterization: CharacterizationStatus


class CharacterizationResult(BaseModel):
    """One finished test. Torque bandwidth, damping and stiffness give a frequency response and its
    -3 dB point; the motor impedance test gives Kong 2009's a1, a2, a3."""

    test: CharacterizationTest
    finished_unix_s: float
    torque_controller: str
    spring: int
    loop_rate_hz: float
    stored_in: str
    #: Damping (N m s/rad) or stiffness (N m/rad) under test.
    gain: float | None = None
    #: The top of the sweep; the response above it is not measured.
    sweep_stop_hz: float | None = None
    bandwidth_hz: float | None = None
    lower_hz: float | None = None
    upper_hz: float | None = None
    uncertainty_hz: float | None = None
    reference_gain: float | None = None
    estimator: str | None = None
    coherence_ok: bool | None = None
    low_coherence_bands_hz: list[list[float]] = []
    repetition_bandwidths_hz: list[float | None] = []
    warnings: list[str] = []
    frequency_hz: list[float] = []
    magnitude_db: list[float] = []
    phase_deg: list[float] = []
    coherence: list[float] = []
    bias_nm: float | None = None
    friction_nm: float | None = None
    damping_nm_s_per_rad: float | None = None
    residual_rms_nm: float | None = None
    points: int | None = None
    motion_offset_s: float | None = None


def _characterization(data: Mapping[str, Any]) -> CharacterizationStatus:
    found = data.get("characterization", {})
    try:
        return CharacterizationStatus.model_validate(found if isinstance(found, dict) else {})
    except ValidationError as exc:
        detail = f"the controller's test status is malformed: {exc}"
        raise HTTPException(status_code=502, detail=detail) from exc


def _status(svc: Svc) -> CharacterizationStatus:
    return _characterization(command(svc, CommandKind.STATUS).data)


@router.post("/api/characterization/tests")
def start_test(body: TestIn, user: CareUser, svc: Svc) -> CharacterizationReply:
    _take_device(svc, user)
    args = body.model_dump(exclude_none=True, mode="json")
    reply = command(svc, CommandKind.START_TEST, args, user=user)
    svc.audit_now(user, f"device.test.{body.test.value}", "device", None)
    return CharacterizationReply(ok=True, characterization=_characterization(reply.data))


@router.get("/api/characterization/status")
def test_status(user: CareUser, svc: Svc) -> CharacterizationStatus:
    """Test, state (idle, running, succeeded, failed), progress 0..1, message, fixture asked for."""
    return _status(svc)


@router.post("/api/characterization/confirm")
def confirm_fixture(user: CareUser, svc: Svc) -> CharacterizationReply:
    """The knee is held, free or moved as the running test asks; on the simulator Genu sets the
    simulated patient first (for an imposed motion, a stiff drive along the test's profile)."""
    _take_device(svc, user)
    status = _status(svc)
    pending = status.fixture
    if not pending:
        raise HTTPException(status_code=409, detail="no test is waiting for a knee fixture")
    if _device_kind(svc) is DeviceKind.SIMULATED:
        sim = _simulator(svc, user)
        behaviour = fixture_patient(pending)
        if behaviour is not None:
            _sim_call(lambda: sim.set_behaviour(behaviour))
        else:  # an imposed motion: the simulated patient drives the knee along the test's profile
            motion = _imposed_motion(status.fixture_motion, pending)
            _sim_call(lambda: sim.impose_motion(motion))
    reply = command(svc, CommandKind.START_TEST, {"confirm": True}, user=user)
    svc.audit_now(user, f"device.test.fixture.{pending}", "device", None)
    return CharacterizationReply(ok=True, characterization=_characterization(reply.data))


@router.get("/api/characterization/results/{test}")
def test_result(test: CharacterizationTest, user: CareUser, svc: Svc) -> CharacterizationResult:
    """The newest result of `test` on this controller: bandwidth and FRF, or Kong's a1, a2, a3."""
    if svc.link is None:
        raise HTTPException(status_code=503, detail="controller not connected")
    reply = svc.link.request(
        CommandKind.START_TEST, {"result": test.value}, timeout_s=svc.settings.controller_timeout_s
    )
    if not reply.ok:
        raise HTTPException(status_code=404, detail=reply.reason)
    result = reply.data.get("result", {})
    try:
        return CharacterizationResult.model_validate(result if isinstance(result, dict) else {})
    except ValidationError as exc:
        detail = f"the controller's test result is malformed: {exc}"
        raise HTTPException(status_code=502, detail=detail) from exc
