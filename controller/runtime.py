"""The controller's tick: drive, control chain, safety and link together (the command handler and
the status: controller/runtime_commands.py).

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

from mypy_extensions import mypyc_attr

from controller.assess.host import ControllerAssessment
from controller.assist.assist_as_needed import AssistAsNeeded
from controller.control.chain import ControlChain, TickOutput
from controller.control.torque import TorqueController, make_torque_controller
from controller.device.bus_log import SessionBusLog
from controller.device.cia402 import DriveState
from controller.device.drive_io import DriveCommand, DriveFeedback
from controller.identify.controller_calibration import ControllerCalibration
from controller.identify.controller_characterization import (
    ControllerCharacterization,
)
from controller.identify.dut import KneeFixture
from controller.link.messages import CommandKind, Reply, TelemetrySample
from controller.loop.deadline import TickStart
from controller.modes import ControlMode, TorqueControllerKind
from controller.records import builder
from controller.runtime_commands import RuntimeCommands
from controller.safety.design_gate import DesignGate, LoopModel
from controller.safety.faults import FaultCode, FaultReaction
from controller.safety.states import MOVING_STATES, DriveAction
from controller.safety.supervisor import SafetyOutput, SafetySupervisor
from controller.safety.tick_io import safety_inputs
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


def telemetry_sample(
    *,
    seq: int,
    t_s: float,
    unix_time_s: float,
    drive_state: str,
    mode: str,
    torque_controller: str,
    gait_phase: str,
    gait_progress: float,
    knee_angle_rad: float,
    knee_velocity_rad_per_s: float,
    reference_angle_rad: float,
    reference_velocity_rad_per_s: float,
    stiffness_nm_per_rad: float,
    damping_nm_s_per_rad: float,
    desired_torque_nm: float,
    measured_torque_nm: float,
    deflection_rad: float,
    motor_velocity_command_rpm: float,
    motor_velocity_rpm: float,
    current_a: float,
    period_us: float,
    compute_us: float,
    overrun: bool,
    limit_flags: int,
    fault: str,
) -> TelemetrySample:
    """A `TelemetrySample` by keyword, handed to its builder positionally (compiled, the keywords
    are resolved at compile time; 25 keywords to the builder cost several microseconds a tick).
    The order is the record's, checked field by field by tests/controller/test_runtime_telemetry.py."""
    return _make_sample(
        seq,
        t_s,
        unix_time_s,
        drive_state,
        mode,
        torque_controller,
        gait_phase,
        gait_progress,
        knee_angle_rad,
        knee_velocity_rad_per_s,
        reference_angle_rad,
        reference_velocity_rad_per_s,
        stiffness_nm_per_rad,
        damping_nm_s_per_rad,
        desired_torque_nm,
        measured_torque_nm,
        deflection_rad,
        motor_velocity_command_rpm,
        motor_velocity_rpm,
        current_a,
        period_us,
        compute_us,
        overrun,
        limit_flags,
        fault,
    )


#: No new EMCY this tick (the usual case; one shared empty tuple).
_NO_EMCY: tuple[int, ...] = ()


# Compiled with the hot path (controller/compiled.py), as a Python class: its command handler is
# the pure RuntimeCommands mixin, and a native class cannot inherit from a Python one.
@mypyc_attr(native_class=False)
class ControllerRuntime(RuntimeCommands):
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
        # The session's own mode (its last accepted SET_MODE and live impedance), which ENABLE puts
        # back once the chain's is stale: a procedure took the chain over, or the session closed
        # during its stop ramp (runtime_commands.py `_restore_session_mode`).
        self._session_mode_args: dict[str, Any] | None = None
        self._chain_mode_stale = False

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
        # By keyword on purpose: one slip in a positional order would feed the supervisor the
        # wrong signal without any error (safety_inputs builds the tuple positionally, cheaply).
        inputs = safety_inputs(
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
        # `_value_`, not `value`: the same string, read from the member's own attributes without
        # the enum's Python-level property (five of those a tick cost several microseconds).
        sample = telemetry_sample(
            seq=self._seq,
            t_s=start.t_s,
            unix_time_s=self._wall(),
            drive_state=self.drive.state._value_,
            mode=out.mode._value_,
            torque_controller=out.torque_controller._value_,
            gait_phase=out.gait_phase._value_ if out.gait_phase is not None else "",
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
            fault=fault.code._value_ if fault is not None else "",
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
