"""The controller's tick and its command handler: drive, control chain, safety and link together.

One tick, in this order (see docs/architecture.md):
1. the link is polled: emergency stops first, then a few commands;
2. the newest TPDO set is read (never waiting on the bus);
3. the control chain senses, estimates the gait phase and computes tau_d; its limiter hook hands
   tau_d to the safety supervisor, which clamps it (torque, range, ramps) or stops;
4. the torque controller's motor velocity command is clamped by the supervisor, and the drive's
   CiA 402 state is stepped towards what the supervisor allows;
5. the RPDO (controlword, target velocity) is written and SYNC sent: the drive applies it and
   answers with the next TPDO set;
6. the tick's telemetry sample is handed to the link thread, which sends it and keeps it in the
   ring buffer.

The CAN frames are the tick's only socket I/O: the link thread does the rest (docs/architecture.md).

The same code runs against the real EPOS and the simulated one: only the CAN bus differs.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from typing import Any, Protocol

from controller import commands
from controller.assess.host import ControllerAssessment
from controller.assess.protocol import AssessmentLimits
from controller.assess.protocol import parse_request as parse_assessment
from controller.assist.assist_as_needed import AssistAsNeeded
from controller.assist.command import parse_start as parse_assist
from controller.contract.enums import AssistAction, CharacterizationTest, GaitTiming
from controller.control.chain import ControlChain, TickOutput
from controller.control.schedule import StiffnessSchedule
from controller.control.torque import TorqueController, make_torque_controller
from controller.device.bus_log import SessionBusLog
from controller.device.cia402 import DriveState
from controller.device.drive_io import DriveCommand, DriveFeedback
from controller.errors import CommandRejected, GenuError
from controller.identify.calibration_store import save_calibration
from controller.identify.controller_calibration import CalibrationProcedure, ControllerCalibration
from controller.identify.controller_characterization import (
    ControllerCharacterization,
    parse_request,
    store_result,
)
from controller.identify.dut import KneeFixture
from controller.identify.spring_calibration import SpringCalibrationSpec
from controller.link.messages import CommandKind, Reply, TelemetrySample
from controller.loop.deadline import TickStart
from controller.modes import ControlMode, TorqueControllerKind
from controller.records import builder
from controller.safety.design_gate import DesignGate, LoopModel
from controller.safety.faults import FaultCode, FaultReaction
from controller.safety.limits import SafetyLimits
from controller.safety.states import MOVING_STATES, DriveAction
from controller.safety.supervisor import SafetyInputs, SafetyOutput, SafetySupervisor
from controller.session_gate import SessionGate
from controller.settings import ControllerSettings

log = logging.getLogger(__name__)


class Drive(Protocol):
    """What the runtime needs of the drive: the EPOS master (controller/device/epos_master.py)."""

    def read_feedback(self) -> DriveFeedback: ...
    def write_command(self, command: DriveCommand) -> None: ...
    def sync(self) -> None: ...
    def step(self, target: DriveState) -> DriveState: ...
    def reset_fault(self) -> None: ...
    def time_since_drive_heartbeat_s(self) -> float: ...
    def quick_stop_now(self) -> None: ...

    @property
    def controlword(self) -> int: ...

    @property
    def state(self) -> DriveState: ...

    @property
    def emcy_codes(self) -> tuple[int, ...]: ...


class Link(Protocol):
    """The controller's end of the link (controller/link/server.py LinkServer)."""

    def poll(self, handler: Callable[[CommandKind, dict[str, Any]], Reply]) -> int: ...
    def publish(self, sample: TelemetrySample) -> None: ...
    def clear_estop(self) -> None: ...


#: What each supervisor action asks of the CiA 402 state machine.
_TARGET_STATE: dict[DriveAction, DriveState] = {
    DriveAction.DISABLED: DriveState.SWITCHED_ON,
    DriveAction.RUN: DriveState.OPERATION_ENABLED,
    DriveAction.HOLD: DriveState.OPERATION_ENABLED,
    DriveAction.QUICK_STOP: DriveState.QUICK_STOP_ACTIVE,
}


# The tick's records, built without the frozen dataclasses' per-field setattr (records.builder).
_make_sample = builder(TelemetrySample)
_make_command = builder(DriveCommand)

#: No new EMCY this tick (the usual case; one shared empty tuple).
_NO_EMCY: tuple[int, ...] = ()

#: Drive states only an explicit fault reset leaves.
_DRIVE_FAULT_STATES = (DriveState.FAULT, DriveState.FAULT_REACTION_ACTIVE)


class ControllerRuntime:
    """Owns the chain and the supervisor; `tick()` runs in the loop thread, `handle()` from poll()."""

    def __init__(
        self,
        settings: ControllerSettings,
        drive: Drive,
        chain: ControlChain,
        supervisor: SafetySupervisor,
        link: Link,
        *,
        calibration_loaded: bool,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
        reference_torque: Callable[[], float] | None = None,
        fixture_setter: Callable[[KneeFixture], None] | None = None,
        loop_model: LoopModel | None = None,
    ) -> None:
        self.settings = settings
        self.drive = drive
        self.chain = chain
        self._units = chain.sensing.units  # the drive's counts, rpm and mA to SI for the chain
        self.supervisor = supervisor
        self.link = link
        self.calibration_loaded = calibration_loaded
        self._clock = clock
        self._wall = wall_clock
        self._seq = 0
        self._emcy_seen = 0
        self._last_console_s = -math.inf
        self._last_backend_s = -math.inf
        self._safety: SafetyOutput | None = None
        # What the limiter hook (called inside chain.tick) needs from the tick in progress.
        self._tick_feedback: DriveFeedback | None = None
        self._tick_consecutive_overruns = 0
        # When the last SYNC went out and how long before the read it was: the supervisor judges a
        # missing TPDO set only once the drive has had its answer window.
        self._last_sync_sent_s = -math.inf
        self._tick_feedback_wait_s = math.inf
        #: Time the last tick spent sending its frames (`drive.sync()`), s: the bus I/O part of the
        #: tick's compute time (bench/bench_loop.py reports both).
        self.last_bus_io_s = 0.0
        #: Time the last tick spent after its SYNC went out (procedures' bookkeeping, telemetry), s.
        self.last_after_sync_s = 0.0
        #: Motion commands only inside a session the backend opened (controller/session_gate.py).
        self.sessions = SessionGate()
        #: The CAN log of each session (GENU_BUS_LOG_DIR; set by controller/app.py), or None.
        self.session_bus_log: SessionBusLog | None = None
        #: What the controller drives, read from the drive at boot (controller/device/identity.py).
        self.identity: dict[str, Any] = {}
        # Stops emergency_stop() recorded that the link is still to hand to the handler (bounded: a
        # link without an estop callback never consumes what a direct caller recorded).
        self.last_sample: TelemetrySample | None = None
        self.last_output: TickOutput | None = None
        chain.set_desired_torque_limiter(self._limit_desired_torque)  # called between tau_d and K(z)
        # ENABLE needs the design check of the running controller (controller/safety/design_gate.py).
        # Every kind SET_TORQUE_CONTROLLER can build is checked now, before the loop starts, so that
        # no check competes with the tick for the interpreter and a switch finds its verdict ready.
        # The controllers themselves are built here too, once per kind: building one (Tustin
        # discretisation) on the loop thread took 1 to 6 ms alone and up to 550 ms in a loaded
        # controller, which silenced the heartbeat and tripped the drive's consumer (EMCY 0x8130)
        # at a session's start. A switch reuses the instance; reset_bumpless re-initialises
        # all of its state.
        self.design_gate = DesignGate(loop_model or LoopModel.for_spring(settings.spring))
        self._torque_controllers: dict[TorqueControllerKind, TorqueController] = {
            chain.torque_controller.kind: chain.torque_controller
        }
        for other in TorqueControllerKind:
            if other not in self._torque_controllers:
                self._torque_controllers[other] = make_torque_controller(
                    other, chain.dt_s, spring_number=settings.spring
                )
        for controller in self._torque_controllers.values():
            self.design_gate.prime(controller)
        # CALIBRATE: a procedure in a worker thread while this loop keeps ticking. The reference
        # torque is an external torque sensor channel; without one only the backlash is recentred.
        self.calibration = ControllerCalibration(
            settings.loop_rate_hz, reference_torque=reference_torque, fixture_setter=fixture_setter
        )
        # START_TEST: frequency response and motor impedance, run like a calibration procedure.
        self.characterization = ControllerCharacterization(
            settings.loop_rate_hz, reference_torque=reference_torque, fixture_setter=fixture_setter
        )
        # ASSESS: the knee assessments of a seated patient, run like a test (controller/assess/host.py).
        self.assessment = ControllerAssessment(settings.loop_rate_hz, wall_clock=wall_clock)
        # ASSIST: each phase's stiffness adapts over gait cycles (controller/assist/).
        self.assist: AssistAsNeeded | None = None

    # ------------------------------------------------------------------ the tick

    def tick(self, start: TickStart) -> None:
        self.link.poll(self.handle)
        feedback = self.drive.read_feedback()
        self._tick_feedback_wait_s = self._clock() - self._last_sync_sent_s
        prev = start.previous
        self._tick_feedback = feedback
        self._tick_consecutive_overruns = prev.consecutive_overruns if prev else 0
        procedure_velocity = self.calibration.before_tick(self.chain)  # rad/s; None unless a procedure
        if procedure_velocity is None:
            procedure_velocity = self.characterization.before_tick(self.chain)
        if procedure_velocity is None:
            procedure_velocity = self.assessment.before_tick(self.chain)
        out = self.chain.tick(self._units.measurement(feedback), start.t_s)
        safety = self._safety
        assert safety is not None  # set by the limiter hook inside chain.tick
        # A latched fault's stop is the chain's (a compliant stop's zero-torque loop), never a
        # procedure's own velocity, from the tick it latches.
        if procedure_velocity is None or safety.active_fault is not None:
            requested = out.motor_velocity_command_rad_per_s
        else:
            requested = procedure_velocity
        velocity = self.supervisor.clamp_motor_velocity_command(requested)
        action = safety.drive_action
        if action is not DriveAction.RUN:
            velocity = 0.0
        self._follow_safety(safety)
        if velocity != out.motor_velocity_command_rad_per_s:
            self.chain.applied_command(velocity)
        rpm = self._units.setpoint_rpm(velocity)  # the drive's units, here only
        self.drive.step(_TARGET_STATE[action])
        self.drive.write_command(_make_command(self.drive.controlword, round(rpm)))
        io_start_s = self._clock()
        self.drive.sync()  # the tick's frames go out: RPDO1, heartbeat when due, SYNC
        self._last_sync_sent_s = self._clock()
        self.last_bus_io_s = self._last_sync_sent_s - io_start_s
        self.last_output = out
        assist = self.assist
        if assist is not None and out.enabled and out.mode is ControlMode.VARIABLE_IMPEDANCE:
            adapted = assist.observe(out)
            if adapted is not None:  # the follower ramps to it from the next tick
                self.chain.load_schedule(adapted)
        self._calibration_tick(out, feedback, velocity, safety)
        self._characterization_tick(out, feedback, velocity, safety)
        if self.assessment.active:
            fault = safety.active_fault
            self.assessment.after_tick(
                out,
                feedback,
                velocity,
                None if fault is None else f"fault {fault.code.value}: {fault.message}",
                self.supervisor.state in MOVING_STATES,
            )
        self._publish(start, out, safety, rpm, feedback)
        self.last_after_sync_s = self._clock() - self._last_sync_sent_s

    def _limit_desired_torque(self, tau_d: float) -> float:
        """Called by the chain with tau_d; returns what the torque controller may track."""
        sensed = self.chain.last_sensed
        feedback = self._tick_feedback
        assert feedback is not None  # the hook runs only inside tick()
        now = self._clock()
        drive = self.drive
        emcy = drive.emcy_codes
        new_emcy = _NO_EMCY
        if len(emcy) != self._emcy_seen:  # rare: only then build the tuple of new codes
            new_emcy = tuple(c for c in emcy[self._emcy_seen :] if c != 0)
            self._emcy_seen = len(emcy)
        supervisor = self.supervisor
        # By keyword on purpose: a positional build would be about 2 us cheaper, and one slip in
        # the order would feed the supervisor the wrong signal without any error.
        inputs = SafetyInputs(
            mode=self.chain.mode,
            knee_angle_rad=sensed.knee_angle_rad,
            knee_velocity_rad_per_s=sensed.knee_velocity_rad_per_s,
            deflection_rad=sensed.deflection_rad,
            measured_torque_nm=sensed.torque_nm,
            motor_position_counts=feedback.motor_position_counts,
            output_position_counts=feedback.output_position_counts,
            desired_torque_nm=tau_d,
            motor_velocity_command_rad_per_s=0.0,  # clamped after the torque controller, see tick()
            feedback_fresh=feedback.fresh,
            time_since_drive_heartbeat_s=drive.time_since_drive_heartbeat_s(),
            consecutive_overruns=self._tick_consecutive_overruns,
            time_since_console_s=now - self._last_console_s,
            time_since_backend_s=now - self._last_backend_s,
            session_active=supervisor.state in MOVING_STATES,
            enable_requested=False,
            # The runtime exists only once boot() wrote and read back every drive parameter.
            drive_verified=True,
            # While a procedure runs it stands in for the calibration it is establishing.
            calibration_loaded=self.calibration_loaded or self.calibration.active,
            emcy_codes=new_emcy,
            motor_current_a=sensed.current_a,
            motor_velocity_rad_per_s=sensed.motor_velocity_rad_per_s,
            feedback_wait_s=self._tick_feedback_wait_s,
        )
        safety = supervisor.check(inputs)
        self._safety = safety
        return safety.allowed_torque_nm

    def _calibration_tick(
        self, out: TickOutput, feedback: DriveFeedback, velocity: float, safety: SafetyOutput
    ) -> None:
        if not self.calibration.active:
            return
        fault = safety.active_fault
        done = self.calibration.after_tick(
            out,
            feedback,
            velocity,
            None if fault is None else f"fault {fault.code.value}: {fault.message}",
            self.supervisor.state in MOVING_STATES,
        )
        if done is not None:
            self.chain.sensing.calibration = done
            self.chain.sensing.reset()
            self.calibration_loaded = True
            log.info("calibration loaded: %s", self.calibration.status()["message"])

    def _characterization_tick(
        self, out: TickOutput, feedback: DriveFeedback, velocity: float, safety: SafetyOutput
    ) -> None:
        if not self.characterization.active:
            return
        fault = safety.active_fault
        if self.characterization.after_tick(
            out,
            feedback,
            velocity,
            None if fault is None else f"fault {fault.code.value}: {fault.message}",
            self.supervisor.state in MOVING_STATES,
        ):
            log.info("test ended: %s", self.characterization.status()["message"])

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
        return Reply.accept(**self.status())

    def _assist(self, args: dict[str, Any]) -> Reply:
        """ASSIST {action: start, bounds, ...} on the loaded schedule in variable impedance;
        {action: freeze|resume|reset|stop}."""
        action = commands.enum_value(args, "action", AssistAction)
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
        return Reply.accept(**self.status())

    def _follow_safety(self, safety: SafetyOutput) -> None:
        """The chain runs its torque loop only while the supervisor lets the drive run."""
        run = safety.drive_action is DriveAction.RUN and self.drive.state is DriveState.OPERATION_ENABLED
        chain = self.chain
        enabled = chain.enabled
        if run and not enabled:
            chain.enable()
        elif not run and enabled:
            chain.disable()
        for record in safety.new_faults:
            log.warning("fault %s: %s", record.code.value, record.message)

    def _publish(
        self, start: TickStart, out: TickOutput, safety: SafetyOutput, rpm: float, feedback: DriveFeedback
    ) -> None:
        prev = start.previous
        fault = safety.active_fault
        sample = _make_sample(
            seq=self._seq,
            t_s=start.t_s,
            unix_time_s=self._wall(),
            drive_state=self.drive.state.value,
            mode=out.mode.value,
            torque_controller=out.torque_controller.value,
            gait_phase=out.gait_phase.value if out.gait_phase is not None else "",
            gait_progress=out.gait_progress,
            knee_angle_rad=out.knee_angle_rad,
            knee_velocity_rad_per_s=out.knee_velocity_rad_per_s,
            reference_angle_rad=out.reference_angle_rad,
            reference_velocity_rad_per_s=out.reference_velocity_rad_per_s,
            stiffness_nm_per_rad=out.stiffness_nm_per_rad,
            damping_nm_s_per_rad=out.damping_nm_s_per_rad,
            desired_torque_nm=out.desired_torque_nm,
            measured_torque_nm=out.measured_torque_nm,
            deflection_rad=out.deflection_rad,
            motor_velocity_command_rpm=rpm,
            motor_velocity_rpm=float(feedback.motor_velocity_rpm),
            current_a=out.current_a,
            period_us=start.period_s * 1e6,
            compute_us=prev.compute_s * 1e6 if prev else 0.0,
            overrun=bool(prev.overrun) if prev else False,
            limit_flags=safety.limit_flags,
            fault=fault.code.value if fault is not None else "",
        )
        self._seq += 1
        self.last_sample = sample
        self.link.publish(sample)

    # ------------------------------------------------------------------ emergency stop (any thread)

    def emergency_stop(self, reason: str) -> None:
        """Top priority, from the link's estop thread (`on_estop`); returns once a stop was commanded.

        With the quick-stop reaction the drive is told at once (RPDO with the quick-stop controlword).
        A compliant stop needs the torque loop, so the next tick applies it; this thread waits up to
        two loop periods (at least 5 ms) for that tick, and if none ran (the loop thread is stuck)
        it sends the drive's quick stop itself and the stop latches as a quick stop. A failed quick
        stop raises, so the link does not report `stopped`.

        The link then hands the same stop to the command handler as ESTOP marked `applied`: one
        press, one fault record, one log line.
        """
        supervisor = self.supervisor
        supervisor.emergency_stop(reason)
        if supervisor.reaction(FaultCode.EMERGENCY_STOP) is FaultReaction.QUICK_STOP:
            self._quick_stop_now()
            return
        period_s = 1.0 / self.settings.loop_rate_hz
        # Two periods, at least 5 ms: a 1 kHz loop under load misses 2 ms often; a stuck one never ticks.
        wait_s = max(2.0 * period_s, 0.005)
        deadline_s = time.monotonic() + wait_s
        while supervisor.estop_pending and time.monotonic() < deadline_s:
            time.sleep(period_s / 8.0)
        if supervisor.escalate_pending_estop(period_s):
            log.error("no control tick within %.1f ms of the emergency stop: quick stop", 1e3 * wait_s)
            self.drive.quick_stop_now()  # a failure propagates: the stop was not commanded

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

    # ------------------------------------------------------------------ commands (loop thread)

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
            self._last_console_s = now  # enabling is a clinician's action at the console
            if self.drive.state in _DRIVE_FAULT_STATES:
                # e.g. the heartbeat consumer's stop after a previous controller run died: the
                # supervisor never saw that EMCY, so it must not report the device as enabled.
                raise CommandRejected("the drive is in fault: reset the fault first", field="enable")
            self.design_gate.require_enable(self.chain.torque_controller)
            self.supervisor.enable()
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
                if self.drive.state not in _DRIVE_FAULT_STATES:  # a drive fault alone is still reset
                    raise
            self.drive.reset_fault()
            self.link.clear_estop()
            return Reply.accept(**self.status())
        if kind in (CommandKind.SET_MODE, CommandKind.SET_TORQUE_CONTROLLER, CommandKind.LOAD_SCHEDULE):
            self._refuse_during_procedure(kind)
        if kind in (CommandKind.SET_MODE, CommandKind.LOAD_SCHEDULE) and self.assist is not None:
            self.assist = None  # the therapist's own schedule or mode ends the adaptation
            log.info("assist-as-needed ended by %s", kind.value)
        if kind is CommandKind.SET_MODE:
            return self._set_mode(args)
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
            return Reply.accept(**self.status())
        if kind is CommandKind.SET_IMPEDANCE:
            self.chain.set_impedance(commands.impedance(args))
            return Reply.accept(**self.status())
        if kind is CommandKind.SET_LIMITS:
            limits = SafetyLimits.from_settings(self.settings, commands.patient_limits(args))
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

    def _refuse_during_procedure(self, kind: CommandKind) -> None:
        """A calibration or a test owns the chain while it runs; changing it underneath would void
        the measurement and could move the knee in a way the procedure does not expect."""
        if self.calibration.active or self.characterization.active or self.assessment.active:
            raise CommandRejected(
                f"{kind.value}: refused while a calibration, a test or an assessment runs; stop it first",
                field="kind",
            )

    def _set_mode(self, args: dict[str, Any]) -> Reply:
        mode = commands.enum_value(args, "mode", ControlMode)
        signal = commands.torque_signal(args) if mode is ControlMode.TORQUE_TRACKING else None
        impedance = commands.impedance(args) if mode is ControlMode.FIXED_IMPEDANCE else None
        angle = commands.optional_number(args, "equilibrium_angle_rad", low=-0.5, high=2.5, unit="rad")
        # Where the gait progress comes from: the reference's clock unless the patient sets the pace.
        timing = commands.optional_enum_value(args, "gait_timing", GaitTiming, GaitTiming.TRAJECTORY)
        self.chain.set_mode(
            mode, signal=signal, impedance=impedance, equilibrium_angle_rad=angle, gait_timing=timing
        )
        return Reply.accept(**self.status())

    def shutdown(self, ticks: int = 20) -> None:
        """Orderly exit: power stage off over a few SYNC cycles, then stop the heartbeat."""
        self.supervisor.disable()
        for _ in range(ticks):
            if self.drive.state in (DriveState.SWITCH_ON_DISABLED, DriveState.FAULT):
                break
            self.drive.step(DriveState.SWITCH_ON_DISABLED)
            self.drive.write_command(DriveCommand(self.drive.controlword, 0))
            self.drive.sync()
            time.sleep(1.0 / self.settings.loop_rate_hz)

    def status(self) -> dict[str, Any]:
        fault = self.supervisor.active_fault
        return {
            "drive_state": self.drive.state.value,
            "safety_state": self.supervisor.state.value,
            "enabled": self.supervisor.state in MOVING_STATES,
            "mode": self.chain.mode.value,
            "gait_timing": self.chain.gait_timing.value,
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
