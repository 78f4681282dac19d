"""The runtime's command handler: each command from the link, checked and applied in the loop
thread between ticks, and the status every reply carries. Mixed into ControllerRuntime."""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from controller import commands
from controller.assess.host import ControllerAssessment
from controller.assess.protocol import AssessmentLimits
from controller.assess.protocol import parse_request as parse_assessment
from controller.assist.assist_as_needed import AssistAsNeeded
from controller.assist.command import parse_start as parse_assist
from controller.contract.enums import ONLINE_TIMING_MODE, AssistAction, CharacterizationTest, GaitTiming
from controller.control.chain import ControlChain
from controller.control.schedule import StiffnessSchedule
from controller.control.torque import TorqueController
from controller.device.bus_log import SessionBusLog
from controller.device.cia402 import FAULT_STATES
from controller.errors import CommandRejected, GenuError
from controller.identify.calibration_store import save_calibration
from controller.identify.controller_calibration import CalibrationProcedure, ControllerCalibration
from controller.identify.controller_characterization import (
    ControllerCharacterization,
    parse_request,
    store_result,
)
from controller.identify.spring_calibration import SpringCalibrationSpec
from controller.link.messages import CommandKind, Reply
from controller.modes import ControlMode, TorqueControllerKind
from controller.safety.design_gate import DesignGate
from controller.safety.faults import FaultCode, FaultReaction
from controller.safety.limits import SafetyLimits
from controller.safety.states import MOVING_STATES
from controller.safety.supervisor import SafetySupervisor
from controller.session_gate import SessionGate
from controller.settings import ControllerSettings

if TYPE_CHECKING:
    from controller.runtime import Drive, Link

log = logging.getLogger("controller.runtime")

#: Commands that change what the chain renders: refused while a procedure owns it.
_CHAIN_SETTINGS = frozenset(
    {
        CommandKind.SET_MODE,
        CommandKind.SET_TORQUE_CONTROLLER,
        CommandKind.LOAD_SCHEDULE,
        CommandKind.SET_IMPEDANCE,
    }
)


def _widened(now: SafetyLimits, new: SafetyLimits) -> str | None:
    """The first patient limit `new` widens beyond `now`, None if it widens none."""
    if new.torque_limit_nm > now.torque_limit_nm:
        return "torque_limit_nm"
    if new.knee_min_rad < now.knee_min_rad:
        return "knee_min_rad"
    if new.knee_max_rad > now.knee_max_rad:
        return "knee_max_rad"
    if new.knee_speed_limit_rad_per_s > now.knee_speed_limit_rad_per_s:
        return "knee_speed_limit_rad_per_s"
    return None


class RuntimeCommands:
    """`handle()` and what it dispatches to, on the state ControllerRuntime sets up."""

    settings: ControllerSettings
    drive: Drive
    chain: ControlChain
    supervisor: SafetySupervisor
    link: Link
    calibration_loaded: bool
    sessions: SessionGate
    session_bus_log: SessionBusLog | None
    identity: dict[str, Any]
    design_gate: DesignGate
    calibration: ControllerCalibration
    characterization: ControllerCharacterization
    assessment: ControllerAssessment
    assist: AssistAsNeeded | None
    _session_mode_args: dict[str, Any] | None
    _chain_mode_stale: bool
    _clock: Callable[[], float]
    _wall: Callable[[], float]
    _seq: int
    _last_console_s: float
    _last_backend_s: float
    _torque_controllers: dict[TorqueControllerKind, TorqueController]

    def handle(self, kind: CommandKind, args: dict[str, Any]) -> Reply:
        now = self._clock()
        self._last_backend_s = now
        try:
            self.sessions.require(kind, args)
            return self._dispatch(kind, args, now)
        except CommandRejected as exc:
            if exc.field == "session":
                log.warning("%s refused: %s", kind.value, exc.reason)
            return Reply.refuse(exc.reason, field=exc.field)
        except GenuError as exc:
            return Reply.refuse(str(exc))

    def _dispatch(self, kind: CommandKind, args: dict[str, Any], now: float) -> Reply:
        if kind is CommandKind.OPEN_SESSION:
            was_open = self.sessions.current
            opened = self.sessions.open(args, self._wall())
            log.info("session %s opened by %s", opened.session_id, opened.account)
            if self.session_bus_log is not None and opened is not was_open:  # not a backend's reopen
                self.session_bus_log.open(opened.session_id, opened.opened_at_unix_s)
            return Reply.accept(**self.status())
        if kind is CommandKind.CLOSE_SESSION:
            closed = self.sessions.close(args)
            # Nothing moves outside a session: closing it stops like the clinician's stop.
            self.supervisor.disable()
            self.calibration.abort(f"session {closed.session_id} closed")
            self.characterization.abort(f"session {closed.session_id} closed")
            self.assessment.abort(f"session {closed.session_id} closed")
            self._end_assist(kind)  # the next session starts on its own schedule
            # Nor does anyone inherit this session's mode: an ENABLE before the next SET_MODE (the
            # device screen's) renders no torque. A stop still ramping down ends in the mode it began.
            self._session_mode_args = None
            self._chain_mode_stale = self.supervisor.state in MOVING_STATES
            if not self._chain_mode_stale:
                self.chain.set_mode(ControlMode.TRANSPARENT, gait_timing=GaitTiming.TRAJECTORY)
            if self.session_bus_log is not None:
                self.session_bus_log.close()
            log.info("session %s closed", closed.session_id)
            return Reply.accept(**self.status())
        if kind is CommandKind.HEARTBEAT:
            if args.get("source", "console") == "console":
                self._last_console_s = now
            return Reply.accept()
        if kind is CommandKind.STATUS:
            return Reply.accept(**self.status())
        if kind is CommandKind.ENABLE:
            if self.drive.state in FAULT_STATES:
                # e.g. the heartbeat consumer's stop after a previous controller run died: the
                # supervisor never saw that EMCY, so it must not report the device as enabled.
                raise CommandRejected("the drive is in fault: reset the fault first", field="enable")
            self.design_gate.require_enable(self.chain.torque_controller)
            self._restore_session_mode()
            self.supervisor.enable()
            self._last_console_s = now  # an accepted enable is a clinician's action at the console
            return Reply.accept(**self.status())
        if kind in (CommandKind.DISABLE, CommandKind.STOP):
            self.supervisor.disable()
            # A procedure ends too, even one whose worker has not yet enabled the drive (it would
            # otherwise enable after this stop and wait for a fixture nobody is setting).
            reason = f"{kind.value} by the clinician"
            self.calibration.abort(reason)
            self.characterization.abort(reason)
            self.assessment.abort(reason)
            return Reply.accept(**self.status())
        if kind is CommandKind.ESTOP:
            reason = str(args.get("reason", "emergency stop"))
            if args.get("applied") is not True:  # the link's on_estop call has not applied it
                self._estop_on_loop(reason)
            return Reply.accept(**self.status())
        if kind is CommandKind.RESET_FAULT:
            try:
                self.supervisor.reset_fault()
            except CommandRejected:
                if self.drive.state not in FAULT_STATES:  # a drive fault alone is still reset
                    raise
            self.drive.reset_fault()
            self.link.clear_estop()
            return Reply.accept(**self.status())
        if kind in _CHAIN_SETTINGS:
            self._refuse_during_procedure(kind)
        if kind is CommandKind.SET_MODE:
            self._set_mode(args)
            self._session_mode_args, self._chain_mode_stale = dict(args), False
            self._end_assist(kind)
            return Reply.accept(**self.status())
        if kind is CommandKind.SET_TORQUE_CONTROLLER:
            controller_kind = commands.enum_value(args, "kind", TorqueControllerKind)
            self.chain.set_torque_controller(self._torque_controllers[controller_kind])
            self.design_gate.request(self.chain.torque_controller)  # off the tick; ENABLE waits for it
            return Reply.accept(**self.status())
        if kind is CommandKind.LOAD_SCHEDULE:
            phases = args.get("schedule")
            if not isinstance(phases, dict):
                raise CommandRejected("schedule: an object with phases is required", field="schedule")
            self.chain.load_schedule(StiffnessSchedule.from_dict(phases))
            self._end_assist(kind)
            return Reply.accept(**self.status())
        if kind is CommandKind.SET_IMPEDANCE:
            impedance = commands.impedance(args)
            session_mode = (self._session_mode_args or {}).get("mode")
            if not self._chain_mode_stale:
                self.chain.set_impedance(impedance)
            elif session_mode != ControlMode.FIXED_IMPEDANCE.value:
                raise CommandRejected(  # as the chain refuses it outside fixed impedance
                    f"set_impedance: only in fixed_impedance mode (the session's is {session_mode})",
                    field="mode",
                )
            # The live change is the session's mode from now on; with a procedure's mode still in
            # the chain, ENABLE applies it.
            if self._session_mode_args is not None:
                self._session_mode_args = {
                    **self._session_mode_args,
                    "stiffness_nm_per_rad": impedance.stiffness_nm_per_rad,
                    "damping_nm_s_per_rad": impedance.damping_nm_s_per_rad,
                }
            return Reply.accept(**self.status())
        if kind is CommandKind.SET_LIMITS:
            # Under a motion limits only narrow, and never under a procedure, which set its own
            # from them (an assessment of another patient sent its limits into a session).
            self._refuse_during_procedure(kind)
            limits = SafetyLimits.from_settings(self.settings, commands.patient_limits(args))
            widened = _widened(self.supervisor.limits, limits)
            if widened is not None and self.supervisor.state in MOVING_STATES:
                raise CommandRejected(
                    f"{widened}: refused wider while the device moves (limits only narrow under a "
                    "motion); stop it first",
                    field=widened,
                )
            self.supervisor.set_limits(limits)
            return Reply.accept(**self.status())
        if kind is CommandKind.CALIBRATE:
            return self._calibrate(args)
        if kind is CommandKind.START_TEST:
            return self._start_test(args)
        if kind is CommandKind.ASSESS:
            return self._assess(args)
        if kind is CommandKind.ASSIST:
            return self._assist(args)
        raise CommandRejected(f"{kind.value}: not available on this controller", field="kind")

    def _procedure_active(self) -> bool:
        return self.calibration.active or self.characterization.active or self.assessment.active

    def _refuse_during_procedure(self, kind: CommandKind) -> None:
        """A calibration or a test owns the chain while it runs; changing it underneath would void
        the measurement and could move the knee in a way the procedure does not expect."""
        if self._procedure_active():
            raise CommandRejected(
                f"{kind.value}: refused while a calibration, a test or an assessment runs; stop it first",
                field="kind",
            )

    def _refuse_while_faulted(self, procedure: str, field: str) -> None:
        """A procedure enables the drive itself: accepted with a fault latched, it failed a tick later
        (a drive-only fault let it enable once the drive was reset), and its start would count as
        the console's."""
        fault = self.supervisor.active_fault
        if fault is not None or self.drive.state in FAULT_STATES:
            which = f"fault {fault.code.value}" if fault is not None else "a fault of the drive"
            name = procedure.replace("_", " ")
            raise CommandRejected(
                f"{name[0].upper()}{name[1:]} cannot start while the orthosis is stopped by {which}; "
                "check the patient, reset the fault, then start it again",
                field=field,
            )

    def _procedure_started(self, kind: CommandKind) -> None:
        """A procedure's motion is no walk to adapt to, and it sets the chain's mode for its own
        commands: the session's mode comes back at the next ENABLE. Starting one is a clinician's
        action at the console, as ENABLE is: the console watchdog counts from it (a start sent
        before the console's first heartbeat reached this controller tripped it at once)."""
        self._end_assist(kind)
        self._chain_mode_stale = True
        self._last_console_s = self._clock()

    def _restore_session_mode(self) -> None:
        """Resuming a session after a calibration, test or assessment ran in it: the therapy goes on
        in the session's own mode (and gait timing), never in the procedure's last torque step or
        impedance."""
        procedure_running = self._procedure_active()
        if self._chain_mode_stale and not procedure_running:
            if self._session_mode_args is not None:
                self._set_mode(self._session_mode_args)
            else:  # the device screen's session, or none: no mode of its own, so none that moves
                self.chain.set_mode(ControlMode.TRANSPARENT, gait_timing=GaitTiming.TRAJECTORY)
            log.info("mode %s in place of a procedure's or a closed session's", self.chain.mode.value)
        if not procedure_running:
            self._chain_mode_stale = False

    def _end_assist(self, kind: CommandKind) -> None:
        """The therapist's own mode or schedule, once accepted, ends the adaptation (a refused one
        leaves it running), as do a procedure and the session's close."""
        if self.assist is not None:
            self.assist = None
            log.info("assist-as-needed ended by %s", kind.value)

    def _set_mode(self, args: dict[str, Any]) -> None:
        mode = commands.enum_value(args, "mode", ControlMode)
        signal = commands.torque_signal(args) if mode is ControlMode.TORQUE_TRACKING else None
        impedance = commands.impedance(args) if mode is ControlMode.FIXED_IMPEDANCE else None
        angle = commands.optional_number(args, "equilibrium_angle_rad", low=-0.5, high=2.5, unit="rad")
        # Where the gait progress comes from: the reference's clock unless the patient sets the pace.
        timing = commands.optional_enum_value(args, "gait_timing", GaitTiming, GaitTiming.TRAJECTORY)
        if timing is GaitTiming.ONLINE and mode is not ONLINE_TIMING_MODE:
            raise CommandRejected(
                f"gait_timing online is only for mode {ONLINE_TIMING_MODE.value}, not {mode.value}",
                field="gait_timing",
            )
        self.chain.set_mode(
            mode, signal=signal, impedance=impedance, equilibrium_angle_rad=angle, gait_timing=timing
        )

    def _start_test(self, args: dict[str, Any]) -> Reply:
        """START_TEST {test, ...} starts one (controller/identify/controller_characterization.py);
        {confirm: true} confirms the knee fixture; {result: test} returns that test's newest result."""
        if args.get("confirm") is True:
            if not self.characterization.confirm_fixture():
                raise CommandRejected("confirm: no knee fixture is waiting for confirmation", field="confirm")
            return Reply.accept(**self.status())
        if "result" in args:
            test = commands.enum_value(args, "result", CharacterizationTest)
            found = self.characterization.result(test)
            if found is None:
                raise CommandRejected(f"result={test.value}: no result of this test yet", field="result")
            return Reply.accept(result=found)
        limit_nm, rate_hz = self.supervisor.limits.torque_limit_nm, self.settings.loop_rate_hz
        request = parse_request(args, torque_limit_nm=limit_nm, loop_rate_hz=rate_hz)
        if self.supervisor.state in MOVING_STATES or self.calibration.active or self.assessment.active:
            raise CommandRejected(
                f"test={request.test.value}: refused while a session or a calibration runs; stop it first",
                field="test",
            )
        self._refuse_while_faulted(f"the {request.test.value} test", "test")
        if not self.calibration_loaded:
            raise CommandRejected(f"test={request.test.value}: calibrate the spring first", field="test")
        # The tests drive the torque loop: the same design check as ENABLE.
        self.design_gate.require_enable(self.chain.torque_controller)
        directory = self.settings.calibration_dir / "characterization"
        context = {
            "torque_controller": self.chain.torque_controller.kind.value,
            "spring": self.settings.spring,
            "loop_rate_hz": self.settings.loop_rate_hz,
        }
        self.characterization.start(
            request,
            context,
            enable=self.supervisor.enable,
            disable=self.supervisor.disable,
            settle_s=self.supervisor.limits.enable_ramp_s + 0.5,
            store=lambda payload: store_result(directory, payload),
        )
        self._procedure_started(CommandKind.START_TEST)
        return Reply.accept(**self.status())

    def _assess(self, args: dict[str, Any]) -> Reply:
        """ASSESS {kind, body_mass_kg, shank_length_m, ...} starts one within the patient's limits
        (controller/assess/protocol.py); {result: true} returns the newest result."""
        if set(args) == {"result"}:
            found = self.assessment.result()
            if found is None:
                raise CommandRejected("result: no assessment result yet", field="result")
            return Reply.accept(result=found)
        limits = self.supervisor.limits
        allowed = AssessmentLimits(
            limits.knee_min_rad,
            limits.knee_max_rad,
            limits.torque_limit_nm,
            limits.knee_speed_limit_rad_per_s,
        )
        spec = parse_assessment(args, allowed)
        if self.supervisor.state in MOVING_STATES or self.calibration.active or self.characterization.active:
            raise CommandRejected(
                f"kind={spec.kind.value}: refused while a session, a calibration or a test runs; "
                "stop it first",
                field="kind",
            )
        self._refuse_while_faulted(f"the {spec.kind.value} assessment", "kind")
        if not self.calibration_loaded:
            raise CommandRejected(f"kind={spec.kind.value}: calibrate the spring first", field="kind")
        self.design_gate.require_enable(self.chain.torque_controller)
        self.assessment.start(
            spec,
            allowed,
            enable=self.supervisor.enable,
            disable=self.supervisor.disable,
            settle_s=limits.enable_ramp_s + 0.5,
        )
        self._procedure_started(CommandKind.ASSESS)
        return Reply.accept(**self.status())

    def _assist(self, args: dict[str, Any]) -> Reply:
        """ASSIST {action: start, bounds, ...} on the loaded schedule in variable impedance;
        {action: freeze|resume|reset|stop}."""
        action = commands.enum_value(args, "action", AssistAction)
        if action in (AssistAction.START, AssistAction.RESET):  # both change the chain's schedule
            self._refuse_during_procedure(CommandKind.ASSIST)
        if action is AssistAction.START:
            if self.chain.mode is not ControlMode.VARIABLE_IMPEDANCE:
                raise CommandRejected(
                    f"action=start: only in variable_impedance mode (now {self.chain.mode.value})",
                    field="action",
                )
            self.assist = parse_assist(args, self.chain.schedule)
            return Reply.accept(**self.status())
        assist = self.assist
        if assist is None:
            raise CommandRejected(f"action={action.value}: assist-as-needed is not running", field="action")
        if action in (AssistAction.FREEZE, AssistAction.RESUME):
            assist.freeze(action is AssistAction.FREEZE)
        elif action is AssistAction.RESET:
            self.chain.load_schedule(assist.reset())
        else:
            self.assist = None
        return Reply.accept(**self.status())

    def _calibrate(self, args: dict[str, Any]) -> Reply:
        """CALIBRATE {procedure: backlash|spring, dwell_s} starts one; {confirm: true} confirms the
        knee fixture."""
        if args.get("confirm") is True:
            if not self.calibration.confirm_fixture():
                raise CommandRejected("confirm: no knee fixture is waiting for confirmation", field="confirm")
            return Reply.accept(**self.status())
        procedure = commands.enum_value(args, "procedure", CalibrationProcedure)
        if self.supervisor.state in MOVING_STATES or self.characterization.active or self.assessment.active:
            raise CommandRejected(
                f"procedure={procedure.value}: refused while a session is moving or a test runs",
                field="procedure",
            )
        self._refuse_while_faulted(f"the {procedure.value} calibration", "procedure")
        # Procedures may route their commands through the chain: the same design check as ENABLE.
        self.design_gate.require_enable(self.chain.torque_controller)
        dwell_s = commands.optional_number(args, "dwell_s", low=0.05, high=60.0, unit="s")
        spec = SpringCalibrationSpec() if dwell_s is None else SpringCalibrationSpec(dwell_s=dwell_s)
        directory, spring = self.settings.calibration_dir, self.settings.spring
        self.calibration.start(
            procedure,
            self.chain.sensing.calibration,
            enable=self.supervisor.enable,
            disable=self.supervisor.disable,
            store=lambda cal: save_calibration(
                cal, directory, spring, source=f"genu controller, {procedure.value} procedure"
            ),
            spec=spec,
        )
        self._procedure_started(CommandKind.CALIBRATE)
        return Reply.accept(**self.status())

    def _estop_on_loop(self, reason: str) -> None:
        """An emergency stop the link did not apply, from the loop thread: the tick in progress
        applies it (it must not wait for a tick)."""
        self.supervisor.emergency_stop(reason)
        if self.supervisor.reaction(FaultCode.EMERGENCY_STOP) is FaultReaction.QUICK_STOP:
            self._quick_stop_now()

    def _quick_stop_now(self) -> None:
        try:
            self.drive.quick_stop_now()
        except GenuError as exc:  # the loop still sends quick stop on its next tick
            log.error("immediate quick stop failed (%s); the next tick sends it", exc)

    def status(self) -> dict[str, Any]:
        fault = self.supervisor.active_fault
        return {
            "drive_state": self.drive.state.value,
            "safety_state": self.supervisor.state.value,
            "enabled": self.supervisor.state in MOVING_STATES,
            "mode": self.chain.mode.value,
            "gait_timing": self.chain.gait_timing.value,
            # Online timing: the patient's pace is found (the spring follows it) or not yet; the
            # chain clears it whenever the timing changes, so it is never set on the reference's clock.
            "pace_locked": self.chain.pace_locked,
            # The spring's engagement blend under way (controller/control/engagement.py), s.
            "engagement_remaining_s": self.chain.engagement_remaining_s,
            "torque_controller": self.chain.torque_controller.kind.value,
            "fault": fault.code.value if fault is not None else "",
            "fault_reason": fault.message if fault is not None else "",
            "calibrated": self.calibration_loaded,
            "calibration": self.calibration.status(),
            "characterization": self.characterization.status(),
            "assessment": self.assessment.status(),
            "assist": self.assist.status() if self.assist is not None else {"active": False},
            "loop_rate_hz": self.settings.loop_rate_hz,
            "seq": self._seq,
            "torque_limit_nm": self.supervisor.limits.torque_limit_nm,
            # What a patient's limits may narrow but never widen (SET_LIMITS refuses more).
            "configured_limits": {
                "torque_limit_nm": self.settings.torque_limit_nm,
                "knee_min_rad": self.settings.knee_min_rad,
                "knee_max_rad": self.settings.knee_max_rad,
            },
            "design_check": _design_status(self.design_gate, self.chain),
            **self.sessions.status(),
            "session_bus_log": self.session_bus_log.path if self.session_bus_log is not None else "",
            **self.identity,
        }


def _design_status(gate: DesignGate, chain: ControlChain) -> dict[str, Any]:
    verdict = gate.verdict(chain.torque_controller)
    if verdict is None:
        return {"state": "running", "controller": chain.torque_controller.kind.value}
    return verdict.as_status()
