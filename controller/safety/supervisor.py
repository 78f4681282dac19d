"""The safety supervisor: every check, every tick, before the command leaves the controller.

Pure and tick-level: it reads the clock it was given and the `SafetyInputs` of the tick, and returns
what may be sent. It does no I/O; the caller maps `SafetyOutput.drive_action` onto the controlword
and sends the allowed motor velocity.

Use per tick, in this order:
1. the control chain computes the desired torque tau_d;
2. ``out = supervisor.check(inputs)`` with that tau_d;
3. the torque controller runs on ``out.allowed_torque_nm``;
4. ``rpm = supervisor.clamp_motor_velocity_command(omega_m_d_rpm)`` is what goes in the RPDO.
(A caller that already has the velocity command may put it in the inputs and use
``out.allowed_motor_velocity_rpm`` instead of step 4.)

Faults latch: once stopped, motion resumes only after `reset_fault()` and a new enable, and the
torque then returns through a ramp of `limits.enable_ramp_s` (at least 1 s).
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, fields

from controller.errors import CommandRejected
from controller.modes import ControlMode
from controller.safety.clamps import clamp_motor_velocity, clamp_torque
from controller.safety.faults import FaultCode, FaultReaction, FaultRecord
from controller.safety.limits import GEAR_RATIO, MOTOR_COUNTS_PER_REV, SafetyLimits
from controller.safety.states import (
    MOVING_STATES,
    SAFE_STATE_BY_MODE,
    DriveAction,
    LimitFlag,
    SafeState,
    SafetyState,
)

_WHEEL_RAD_PER_MOTOR_COUNT = 2.0 * math.pi / (MOTOR_COUNTS_PER_REV * GEAR_RATIO)
_RAMP = int(LimitFlag.RAMP)
_MOTION_INHIBITED = int(LimitFlag.MOTION_INHIBITED)
_FAULT_LOG_LENGTH = 256


@dataclass(frozen=True, slots=True, kw_only=True)
class SafetyInputs:
    """Everything the supervisor needs from one tick, raw where possible.

    Times since a heartbeat may be +inf (never heard); NaN anywhere is a fault. Counts are the
    drive's int32 positions; they may wrap.
    """

    mode: ControlMode
    knee_angle_rad: float
    knee_velocity_rad_per_s: float
    deflection_rad: float  # theta_ww - theta_l after backlash compensation
    measured_torque_nm: float  # tau_l = k_s * deflection, filtered (CEP 2015 eq. 1 and sec. 3.1)
    motor_position_counts: int
    output_position_counts: int
    desired_torque_nm: float
    motor_velocity_command_rpm: float
    feedback_fresh: bool  # a new TPDO set arrived since the previous tick
    time_since_drive_heartbeat_s: float
    consecutive_overruns: int
    time_since_console_s: float
    time_since_backend_s: float
    session_active: bool
    enable_requested: bool  # edge-triggered: a rising edge asks for enable, a held level does not
    drive_verified: bool  # configured at boot and read back
    calibration_loaded: bool  # spring and backlash calibration loaded or done
    emcy_codes: tuple[int, ...] = ()  # EMCY error codes received since the previous tick


_FLOAT_FIELDS = tuple(f.name for f in fields(SafetyInputs) if f.type in ("float", float))
_TIME_FIELDS = frozenset({"time_since_drive_heartbeat_s", "time_since_console_s", "time_since_backend_s"})


@dataclass(frozen=True, slots=True)
class SafetyOutput:
    state: SafetyState
    drive_action: DriveAction
    allowed_torque_nm: float
    allowed_motor_velocity_rpm: float
    torque_scale: float  # 0..1, the enable / stop ramp
    limit_flags: int  # LimitFlag bits, for telemetry
    new_faults: tuple[FaultRecord, ...] = ()
    active_fault: FaultRecord | None = None  # the fault that latched the current stop


_Condition = tuple[FaultCode, tuple[tuple[str, float], ...], str]


@dataclass(slots=True)
class _Trackers:
    """Per-tick memory of the encoder and bus watchdogs."""

    stale_ticks: int = 0
    ticks_since_fresh: int = 1
    prev_motor_counts: int | None = None
    prev_output_counts: int | None = None
    motor_frozen_since_s: float | None = None
    wheel_travel_since_output_change_rad: float = 0.0


class SafetySupervisor:
    """Checks limits and watchdogs once per tick and latches faults; see the module docstring."""

    def __init__(self, limits: SafetyLimits, clock: Callable[[], float] = time.monotonic) -> None:
        self._limits = limits
        self._clock = clock
        self._lock = threading.RLock()
        self._estop = threading.Event()
        self._estop_reasons: queue.SimpleQueue[str] = queue.SimpleQueue()
        self._state = SafetyState.INHIBITED
        self._scale = 0.0
        self._ramp_t0_s = 0.0
        self._ramp_from = 0.0
        self._stop_is_fault = False
        self._stopped_action = DriveAction.DISABLED
        self._active_fault: FaultRecord | None = None
        self._active_codes: set[FaultCode] = set()
        self._pending_records: list[FaultRecord] = []
        self._enable_pending = False
        self._disable_pending = False
        # A request already held at start-up is not an edge: a clinician must ask after start.
        self._last_enable_level = True
        self._prereq_reason = "the drive is not configured and verified yet"
        self._last_now_s = 0.0
        self._last_sent_rpm = 0.0
        self._trackers = _Trackers()
        self._log: deque[FaultRecord] = deque(maxlen=_FAULT_LOG_LENGTH)

    # ----- commands (any thread) -------------------------------------------------------------

    @property
    def state(self) -> SafetyState:
        return self._state

    @property
    def limits(self) -> SafetyLimits:
        return self._limits

    @property
    def active_fault(self) -> FaultRecord | None:
        return self._active_fault

    @property
    def fault_log(self) -> tuple[FaultRecord, ...]:
        """The most recent faults (up to 256), oldest first."""
        with self._lock:
            return tuple(self._log)

    def set_limits(self, limits: SafetyLimits) -> None:
        """New limits (e.g. another patient's); they apply from the next tick."""
        with self._lock:
            self._limits = limits

    def enable(self) -> None:
        """The clinician's enable; takes effect at the next tick. CommandRejected says why not."""
        with self._lock:
            if self._estop.is_set():
                raise CommandRejected("an emergency stop is pending: reset it first", field="enable")
            if self._state in (SafetyState.STOPPED_FAULT, SafetyState.QUICK_STOP) or (
                self._state is SafetyState.STOPPING and self._stop_is_fault
            ):
                code = self._active_fault.code.value if self._active_fault else "fault"
                raise CommandRejected(f"fault {code} is latched: reset it first", field="enable")
            if self._state is SafetyState.INHIBITED:
                raise CommandRejected(f"cannot enable: {self._prereq_reason}", field="enable")
            if self._state is SafetyState.STOPPING:
                raise CommandRejected("cannot enable while stopping: wait until stopped", field="enable")
            if self._state in (SafetyState.RAMPING_UP, SafetyState.ACTIVE):
                raise CommandRejected("already enabled", field="enable")
            self._enable_pending = True

    def disable(self) -> None:
        """The clinician's stop: torque ramps to zero, then the power stage goes off. No fault."""
        with self._lock:
            self._enable_pending = False
            if self._state in (SafetyState.RAMPING_UP, SafetyState.ACTIVE):
                self._disable_pending = True

    def reset_fault(self) -> None:
        """Clear a latched fault once the stop is complete. Motion needs a new enable afterwards."""
        with self._lock:
            if self._state is SafetyState.STOPPING and self._stop_is_fault:
                raise CommandRejected(
                    "the protective stop is still ramping the torque down: reset once stopped",
                    field="reset_fault",
                )
            if self._state not in (SafetyState.STOPPED_FAULT, SafetyState.QUICK_STOP):
                raise CommandRejected("no latched fault to reset", field="reset_fault")
            self._state = SafetyState.INHIBITED
            self._scale = 0.0
            self._active_fault = None
            # Forget which conditions were active so a fault that persists trips again, recorded anew.
            self._active_codes = set()
            self._enable_pending = False
            self._disable_pending = False
            self._stop_is_fault = False
            self._stopped_action = DriveAction.DISABLED
            self._trackers = _Trackers()

    def emergency_stop(self, reason: str) -> None:
        """Highest priority, safe from any thread, never blocks: the drive quick-stops at the latest
        at the end of the tick in progress (or the next one)."""
        self._estop_reasons.put(str(reason)[:200] or "requested")
        self._estop.set()

    # ----- the tick -----------------------------------------------------------------------------

    def check(self, inputs: SafetyInputs) -> SafetyOutput:
        """All checks for one tick; returns what may leave the controller."""
        with self._lock:
            now, clock_ok = self._now()
            new: list[FaultRecord] = self._pending_records
            self._pending_records = []
            self._honour_estop(now, new)
            conditions = self._conditions(inputs, now)
            if not clock_ok:
                conditions.append((FaultCode.NON_FINITE, (), "the supervisor clock"))
            codes: set[FaultCode] = set()
            for code, values, detail in conditions:
                codes.add(code)
                if code not in self._active_codes:
                    self._latch(FaultRecord.create(code, now, values, detail), inputs.mode, new)
            self._active_codes = codes
            self._advance(inputs, now)
            # An emergency stop that arrived while this tick ran still wins this tick.
            self._honour_estop(now, new)
            out = self._outputs(inputs, tuple(new))
            self._last_sent_rpm = out.allowed_motor_velocity_rpm
            return out

    def clamp_motor_velocity_command(self, command_rpm: float) -> float:
        """The motor velocity command that may be sent now (step 4 of the module docstring)."""
        with self._lock:
            if not math.isfinite(command_rpm):
                record = FaultRecord.create(
                    FaultCode.NON_FINITE, self._last_now_s, (), "the motor velocity command"
                )
                self._latch(record, None, self._pending_records)
            rpm, _ = self._allowed_velocity(command_rpm)
            self._last_sent_rpm = rpm
            return rpm

    # ----- internals ------------------------------------------------------------------------------

    def _now(self) -> tuple[float, bool]:
        now = float(self._clock())
        if not math.isfinite(now):
            return self._last_now_s, False
        self._last_now_s = now
        return now, True

    def _honour_estop(self, now: float, new: list[FaultRecord]) -> None:
        if not self._estop.is_set():
            return
        self._estop.clear()
        reasons: list[str] = []
        while True:
            try:
                reasons.append(self._estop_reasons.get_nowait())
            except queue.Empty:
                break
        if not reasons and self._state is SafetyState.QUICK_STOP:
            return  # its reason was drained with an earlier request
        for reason in reasons or ["requested"]:
            self._latch(FaultRecord.create(FaultCode.EMERGENCY_STOP, now, (), reason), None, new)

    def _latch(self, record: FaultRecord, mode: ControlMode | None, new: list[FaultRecord]) -> None:
        new.append(record)
        self._log.append(record)
        self._enable_pending = False
        self._disable_pending = False
        if self._active_fault is None:
            self._active_fault = record
        if record.reaction is FaultReaction.QUICK_STOP:
            self._state = SafetyState.QUICK_STOP
            self._scale = 0.0
            return
        if self._state in (SafetyState.RAMPING_UP, SafetyState.ACTIVE):
            self._begin_stop(self._last_now_s)
        if self._state is SafetyState.STOPPING:
            self._stop_is_fault = True
            safe = SAFE_STATE_BY_MODE[mode] if mode is not None else SafeState.HOLD
            self._stopped_action = DriveAction.RUN if safe is SafeState.FREE else DriveAction.HOLD
        elif self._state in (SafetyState.INHIBITED, SafetyState.READY):
            # Nothing was moving: stay unpowered, but latched.
            self._state = SafetyState.STOPPED_FAULT
            self._stopped_action = DriveAction.DISABLED

    def _begin_stop(self, now: float) -> None:
        self._state = SafetyState.STOPPING
        self._ramp_t0_s = now
        self._ramp_from = self._scale

    def _advance(self, inputs: SafetyInputs, now: float) -> None:
        """Start-up gating, enable and disable requests, and the ramps."""
        prereqs = inputs.drive_verified and inputs.calibration_loaded
        if not inputs.drive_verified:
            self._prereq_reason = "the drive is not configured and verified"
        elif not inputs.calibration_loaded:
            self._prereq_reason = "the spring and backlash calibration is not loaded"
        edge = inputs.enable_requested and not self._last_enable_level
        self._last_enable_level = inputs.enable_requested
        if self._state is SafetyState.INHIBITED and prereqs:
            self._state = SafetyState.READY
        elif self._state is SafetyState.READY and not prereqs:
            self._state = SafetyState.INHIBITED
        if self._state is SafetyState.READY and (self._enable_pending or edge):
            self._state = SafetyState.RAMPING_UP
            self._ramp_t0_s = now
            self._ramp_from = 0.0
            self._scale = 0.0
        self._enable_pending = False
        if self._disable_pending and self._state in (SafetyState.RAMPING_UP, SafetyState.ACTIVE):
            self._stop_is_fault = False
            self._begin_stop(now)
        self._disable_pending = False
        elapsed = max(0.0, now - self._ramp_t0_s)
        if self._state is SafetyState.RAMPING_UP:
            self._scale = min(1.0, self._ramp_from + elapsed / self._limits.enable_ramp_s)
            if self._scale >= 1.0:
                self._state = SafetyState.ACTIVE
        elif self._state is SafetyState.STOPPING:
            self._scale = max(0.0, self._ramp_from - elapsed / self._limits.stop_ramp_s)
            if self._scale <= 0.0:
                if self._stop_is_fault:
                    self._state = SafetyState.STOPPED_FAULT
                else:
                    self._state = SafetyState.READY if prereqs else SafetyState.INHIBITED
        elif self._state is not SafetyState.ACTIVE:
            self._scale = 0.0

    def _drive_action(self) -> DriveAction:
        if self._state in MOVING_STATES:
            return DriveAction.RUN
        if self._state is SafetyState.STOPPED_FAULT:
            return self._stopped_action
        if self._state is SafetyState.QUICK_STOP:
            return DriveAction.QUICK_STOP
        return DriveAction.DISABLED

    def _allowed_velocity(self, command_rpm: float) -> tuple[float, int]:
        if self._drive_action() is not DriveAction.RUN:
            return 0.0, 0
        return clamp_motor_velocity(command_rpm, self._limits)

    def _outputs(self, inputs: SafetyInputs, new: tuple[FaultRecord, ...]) -> SafetyOutput:
        action = self._drive_action()
        torque = 0.0
        moving = self._state in MOVING_STATES
        if moving:
            clamped, flags = clamp_torque(inputs.desired_torque_nm, inputs.knee_angle_rad, self._limits)
            torque = clamped * self._scale
            if self._scale < 1.0:
                flags |= _RAMP
        else:
            flags = _MOTION_INHIBITED
        rpm, velocity_flags = self._allowed_velocity(inputs.motor_velocity_command_rpm)
        return SafetyOutput(
            state=self._state,
            drive_action=action,
            allowed_torque_nm=torque + 0.0,  # no negative zero in telemetry
            allowed_motor_velocity_rpm=rpm + 0.0,
            torque_scale=self._scale if moving else 0.0,
            limit_flags=flags | velocity_flags,
            new_faults=new,
            active_fault=self._active_fault,
        )

    # ----- the checks -------------------------------------------------------------------------------

    def _conditions(self, inputs: SafetyInputs, now: float) -> list[_Condition]:
        """Every fault condition true this tick (recorded only on its onset)."""
        found: list[_Condition] = []
        bad = [] if _all_acceptable(inputs) else _unacceptable_fields(inputs)
        motor_counts = _as_count(inputs.motor_position_counts)
        output_counts = _as_count(inputs.output_position_counts)
        if motor_counts is None:
            bad.append("motor_position_counts")
        if output_counts is None:
            bad.append("output_position_counts")
        if bad:
            found.append((FaultCode.NON_FINITE, (), ", ".join(bad)))
        moving = self._state in MOVING_STATES or self._drive_action() in (DriveAction.RUN, DriveAction.HOLD)
        if moving and not inputs.drive_verified:
            found.append((FaultCode.DRIVE_NOT_VERIFIED, (), ""))
        if moving and not inputs.calibration_loaded:
            found.append((FaultCode.CALIBRATION_LOST, (), ""))
        if inputs.session_active:
            found += self._link_checks(inputs)
        if not inputs.drive_verified:
            # The bus and encoder watchdogs arm once the drive is configured and its PDOs run.
            self._trackers = _Trackers()
            return found
        found += self._drive_checks(inputs)
        if motor_counts is not None and output_counts is not None:
            found += self._encoder_checks(motor_counts, output_counts, inputs.feedback_fresh, now)
        if inputs.calibration_loaded:
            found += self._sensor_checks(inputs)
        return found

    def _link_checks(self, inputs: SafetyInputs) -> list[_Condition]:
        limits = self._limits
        found: list[_Condition] = []
        if inputs.time_since_console_s > limits.console_timeout_s:
            found.append(
                _cond(
                    FaultCode.CONSOLE_LOST,
                    since_s=inputs.time_since_console_s,
                    timeout_s=limits.console_timeout_s,
                )
            )
        if inputs.time_since_backend_s > limits.backend_timeout_s:
            found.append(
                _cond(
                    FaultCode.BACKEND_LOST,
                    since_s=inputs.time_since_backend_s,
                    timeout_s=limits.backend_timeout_s,
                )
            )
        return found

    def _drive_checks(self, inputs: SafetyInputs) -> list[_Condition]:
        limits = self._limits
        found: list[_Condition] = []
        if inputs.time_since_drive_heartbeat_s > limits.drive_heartbeat_timeout_s:
            found.append(
                _cond(
                    FaultCode.DRIVE_HEARTBEAT_LOST,
                    since_s=inputs.time_since_drive_heartbeat_s,
                    timeout_s=limits.drive_heartbeat_timeout_s,
                )
            )
        # EMCY code 0x0000 is "error reset or no error" (CiA 301): not a fault.
        emcy = tuple(int(code) for code in inputs.emcy_codes if int(code) != 0)
        if emcy:
            detail = ", ".join(f"0x{code & 0xFFFF:04X}" for code in emcy)
            values = tuple((f"emcy_{i}", float(code)) for i, code in enumerate(emcy))
            found.append((FaultCode.DRIVE_EMCY, values, detail))
        if inputs.consecutive_overruns > limits.max_consecutive_overruns:
            found.append(
                _cond(
                    FaultCode.LOOP_OVERRUN,
                    consecutive_overruns=inputs.consecutive_overruns,
                    limit=limits.max_consecutive_overruns,
                )
            )
        return found

    def _encoder_checks(self, motor: int, output: int, fresh: bool, now: float) -> list[_Condition]:
        limits = self._limits
        tr = self._trackers
        found: list[_Condition] = []
        if not fresh:
            tr.stale_ticks += 1
            tr.ticks_since_fresh += 1
            if tr.stale_ticks > limits.max_stale_ticks:
                found.append(
                    _cond(
                        FaultCode.FEEDBACK_STALE,
                        stale_ticks=tr.stale_ticks,
                        limit_ticks=limits.max_stale_ticks,
                    )
                )
            return found
        ticks = tr.ticks_since_fresh
        tr.stale_ticks = 0
        tr.ticks_since_fresh = 1
        if tr.prev_motor_counts is None or tr.prev_output_counts is None:
            tr.prev_motor_counts, tr.prev_output_counts = motor, output
            return found
        d_motor = _wrapped_delta(motor, tr.prev_motor_counts)
        d_output = _wrapped_delta(output, tr.prev_output_counts)
        tr.prev_motor_counts, tr.prev_output_counts = motor, output
        if abs(d_motor) > limits.motor_jump_counts * ticks:
            found.append(
                _cond(
                    FaultCode.MOTOR_ENCODER_JUMP,
                    jump_counts=d_motor,
                    ticks=ticks,
                    limit_counts=limits.motor_jump_counts,
                )
            )
        if abs(d_output) > limits.output_jump_counts * ticks:
            found.append(
                _cond(
                    FaultCode.OUTPUT_ENCODER_JUMP,
                    jump_counts=d_output,
                    ticks=ticks,
                    limit_counts=limits.output_jump_counts,
                )
            )
        # Motor frozen: it was told to turn (the command actually sent last tick) but did not.
        if d_motor == 0 and abs(self._last_sent_rpm) >= limits.frozen_min_command_rpm:
            if tr.motor_frozen_since_s is None:
                tr.motor_frozen_since_s = now
            frozen_s = now - tr.motor_frozen_since_s
            if frozen_s >= limits.frozen_window_s:
                found.append(
                    _cond(
                        FaultCode.MOTOR_ENCODER_FROZEN,
                        motor_position_counts=motor,
                        frozen_s=frozen_s,
                        command_rpm=self._last_sent_rpm,
                    )
                )
        else:
            tr.motor_frozen_since_s = None
        # Output frozen: an intact spring cannot let the worm wheel travel further than its full
        # deflection span while the output stands still, so more travel proves a frozen encoder.
        if d_output != 0:
            tr.wheel_travel_since_output_change_rad = 0.0
        else:
            tr.wheel_travel_since_output_change_rad += d_motor * _WHEEL_RAD_PER_MOTOR_COUNT
            span = limits.deflection_max_rad - limits.deflection_min_rad
            travel = abs(tr.wheel_travel_since_output_change_rad)
            if travel > span:
                found.append(
                    _cond(
                        FaultCode.OUTPUT_ENCODER_FROZEN,
                        output_position_counts=output,
                        wheel_travel_rad=travel,
                        span_rad=span,
                    )
                )
        return found

    def _sensor_checks(self, inputs: SafetyInputs) -> list[_Condition]:
        limits = self._limits
        found: list[_Condition] = []
        torque = inputs.measured_torque_nm
        if math.isfinite(torque) and abs(torque) > limits.measured_torque_trip_nm:
            found.append(
                _cond(
                    FaultCode.TORQUE_LIMIT, measured_torque_nm=torque, trip_nm=limits.measured_torque_trip_nm
                )
            )
        knee = inputs.knee_angle_rad
        device_low = limits.device_knee_min_rad - limits.device_range_margin_rad
        device_high = limits.device_knee_max_rad + limits.device_range_margin_rad
        patient_low = limits.knee_min_rad - limits.patient_range_margin_rad
        patient_high = limits.knee_max_rad + limits.patient_range_margin_rad
        if math.isfinite(knee) and not device_low <= knee <= device_high:
            found.append(
                _cond(
                    FaultCode.KNEE_OUT_OF_DEVICE_RANGE,
                    knee_angle_rad=knee,
                    min_rad=limits.device_knee_min_rad,
                    max_rad=limits.device_knee_max_rad,
                )
            )
        elif math.isfinite(knee) and not patient_low <= knee <= patient_high:
            found.append(
                _cond(
                    FaultCode.KNEE_OUT_OF_PATIENT_RANGE,
                    knee_angle_rad=knee,
                    min_rad=limits.knee_min_rad,
                    max_rad=limits.knee_max_rad,
                    margin_rad=limits.patient_range_margin_rad,
                )
            )
        velocity = inputs.knee_velocity_rad_per_s
        if math.isfinite(velocity) and abs(velocity) > limits.knee_speed_limit_rad_per_s:
            found.append(
                _cond(
                    FaultCode.KNEE_VELOCITY_LIMIT,
                    knee_velocity_rad_per_s=velocity,
                    limit_rad_per_s=limits.knee_speed_limit_rad_per_s,
                )
            )
        deflection = inputs.deflection_rad
        if (
            math.isfinite(deflection)
            and not limits.deflection_min_rad <= deflection <= limits.deflection_max_rad
        ):
            found.append(
                _cond(
                    FaultCode.DEFLECTION_IMPLAUSIBLE,
                    deflection_rad=deflection,
                    min_rad=limits.deflection_min_rad,
                    max_rad=limits.deflection_max_rad,
                )
            )
        return found


def _cond(code: FaultCode, detail: str = "", **values: float) -> _Condition:
    return code, tuple((name, float(value)) for name, value in values.items()), detail


def _all_acceptable(inputs: SafetyInputs) -> bool:
    """Fast path: one sum is finite only if every term is (a false alarm on overflow is re-checked)."""
    total = (
        inputs.knee_angle_rad
        + inputs.knee_velocity_rad_per_s
        + inputs.deflection_rad
        + inputs.measured_torque_nm
        + inputs.desired_torque_nm
        + inputs.motor_velocity_command_rpm
    )
    if not math.isfinite(total):
        return False
    # "Time since" may be +inf (never heard); NaN and -inf are refused.
    return all(
        value == value and value != -math.inf
        for value in (
            inputs.time_since_drive_heartbeat_s,
            inputs.time_since_console_s,
            inputs.time_since_backend_s,
        )
    )


def _unacceptable_fields(inputs: SafetyInputs) -> list[str]:
    return [
        name
        for name in _FLOAT_FIELDS
        if not _acceptable(float(getattr(inputs, name)), allow_inf=name in _TIME_FIELDS)
    ]


def _acceptable(value: float, *, allow_inf: bool) -> bool:
    if math.isnan(value):
        return False
    return (allow_inf and value > 0.0) or math.isfinite(value)


def _as_count(value: int) -> int | None:
    """The count as an int, or None if it is not a finite number."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return int(value)


def _wrapped_delta(new: int, old: int) -> int:
    """new - old on the drive's int32 position counters, across a wrap."""
    return (new - old + (1 << 31)) % (1 << 32) - (1 << 31)
