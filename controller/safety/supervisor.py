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

The tick path is written for its cost (it runs up to 1000 times a second in Python): inputs and
outputs are named tuples rather than frozen dataclasses (whose construction costs several
microseconds here), each check is evaluated once with plain comparisons, and a fault record, its
values and its message are built only on the tick a fault latches.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import replace
from typing import NamedTuple

from controller.errors import CommandRejected
from controller.modes import ControlMode
from controller.safety.clamps import clamp_motor_velocity, clamp_torque
from controller.safety.faults import REACTIONS, FaultCode, FaultReaction, FaultRecord
from controller.safety.limits import (
    GEAR_RATIO,
    MOTOR_COUNTS_PER_REV,
    MOTOR_SIDE_INERTIA_KG_M2,
    MOTOR_TORQUE_CONSTANT_NM_PER_A,
    SafetyLimits,
)
from controller.safety.states import (
    SAFE_STATE_BY_MODE,
    DriveAction,
    LimitFlag,
    SafeState,
    SafetyState,
)

_Q = FaultReaction.QUICK_STOP
_WATCHDOG_CODES = frozenset({FaultCode.CONSOLE_LOST, FaultCode.BACKEND_LOST})
_WHEEL_RAD_PER_MOTOR_COUNT = 2.0 * math.pi / (MOTOR_COUNTS_PER_REV * GEAR_RATIO)
_RAD_PER_S_PER_RPM = 2.0 * math.pi / 60.0
_RAMP = int(LimitFlag.RAMP)
_MOTION_INHIBITED = int(LimitFlag.MOTION_INHIBITED)
_FAULT_LOG_LENGTH = 256
_INF = math.inf
_NO_RECORDS: tuple[FaultRecord, ...] = ()
_NO_CODES: frozenset[FaultCode] = frozenset()

#: A compliant stop left alone ends with the power stage off after this long: it is for the moments
#: after the stop (the leg is not held against a loaded spring), not a state to stay in (docs/safety.md).
COMPLIANT_STOP_MAX_S = 3.0
#: A free-running stop whose measured torque stays beyond the trip level this long (the trip came from
#: the torque loop itself, e.g. an unstable one) escalates to the drive's quick stop.
COMPLIANT_STOP_TORQUE_ESCALATION_S = 0.05

# Module-level aliases: one global lookup instead of an attribute chain on the tick path.
_INHIBITED = SafetyState.INHIBITED
_READY = SafetyState.READY
_RAMPING_UP = SafetyState.RAMPING_UP
_ACTIVE = SafetyState.ACTIVE
_STOPPING = SafetyState.STOPPING
_STOPPED_FAULT = SafetyState.STOPPED_FAULT
_QUICK_STOP_STATE = SafetyState.QUICK_STOP
_RUN = DriveAction.RUN
_HOLD = DriveAction.HOLD
_DISABLED = DriveAction.DISABLED
_QUICK_STOP_ACTION = DriveAction.QUICK_STOP


class SafetyInputs(NamedTuple):
    """Everything the supervisor needs from one tick, raw where possible.

    Times since a heartbeat may be +inf (never heard); NaN anywhere is a fault. Counts are the
    drive's int32 positions; they may wrap. Immutable (a named tuple: cheap to build every tick).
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
    feedback_fresh: bool  # the TPDO set answering the latest SYNC has arrived
    time_since_drive_heartbeat_s: float
    consecutive_overruns: int
    time_since_console_s: float
    time_since_backend_s: float
    session_active: bool
    enable_requested: bool  # edge-triggered: a rising edge asks for enable, a held level does not
    drive_verified: bool  # configured at boot and read back
    calibration_loaded: bool  # spring and backlash calibration loaded or done
    emcy_codes: tuple[int, ...] = ()  # EMCY error codes received since the previous tick
    motor_current_a: float = 0.0  # the drive's current actual (0x6078), same TPDO set
    motor_velocity_rpm: float = 0.0  # the drive's velocity actual (0x606C), same TPDO set
    # Time from sending the previous SYNC to reading this feedback (inf: no SYNC yet or unknown).
    feedback_wait_s: float = _INF


_FLOAT_FIELDS = tuple(
    name
    for name, kind in SafetyInputs.__annotations__.items()
    if getattr(kind, "__forward_arg__", kind) in ("float", float)
)
_TIME_FIELDS = frozenset(
    {"time_since_drive_heartbeat_s", "time_since_console_s", "time_since_backend_s", "feedback_wait_s"}
)


class SafetyOutput(NamedTuple):
    state: SafetyState
    drive_action: DriveAction
    allowed_torque_nm: float
    allowed_motor_velocity_rpm: float
    torque_scale: float  # 0..1, the enable / stop ramp
    limit_flags: int  # LimitFlag bits, for telemetry
    new_faults: tuple[FaultRecord, ...] = ()
    active_fault: FaultRecord | None = None  # the fault that latched the current stop


_Condition = tuple[FaultCode, tuple[tuple[str, float], ...], str]


class _Trackers:
    """Per-tick memory of the encoder, bus and spring watchdogs."""

    __slots__ = (
        "motor_accel_rad_per_s2",
        "motor_frozen_since_s",
        "prev_motor_counts",
        "prev_motor_rpm",
        "prev_output_counts",
        "spring_inconsistent",
        "stale_ticks",
        "ticks_since_fresh",
        "wheel_travel_since_output_change_rad",
    )

    def __init__(self) -> None:
        self.stale_ticks = 0
        self.ticks_since_fresh = 1
        self.prev_motor_counts: int | None = None
        self.prev_output_counts: int | None = None
        self.prev_motor_rpm: float | None = None
        self.motor_frozen_since_s: float | None = None
        self.wheel_travel_since_output_change_rad = 0.0
        self.spring_inconsistent = 0  # consecutive loading samples with too little motor torque
        self.motor_accel_rad_per_s2 = math.nan  # between the last two fresh sets; NaN when unknown


class SafetySupervisor:
    """Checks limits and watchdogs once per tick and latches faults; see the module docstring."""

    def __init__(
        self,
        limits: SafetyLimits,
        clock: Callable[[], float] = time.monotonic,
        reactions: Mapping[FaultCode, FaultReaction] = REACTIONS,
    ) -> None:
        """`reactions`: the reaction per fault; the default is the chosen table (faults.REACTIONS),
        another one is for measuring the alternatives (bench/bench_stop_reactions.py)."""
        missing = set(FaultCode) - set(reactions)
        if missing:
            raise ValueError(f"no reaction for {sorted(c.value for c in missing)}")
        self._reactions = dict(reactions)
        self._limits = limits
        self._clock = clock
        self._lock = threading.RLock()
        # Emergency stops from any thread: a reason in the queue is a pending stop.
        self._estop_reasons: queue.SimpleQueue[str] = queue.SimpleQueue()
        self._state = _INHIBITED
        self._scale = 0.0
        self._ramp_t0_s = 0.0
        self._ramp_from = 0.0
        self._stop_is_fault = False
        self._stopped_action = _DISABLED
        self._compliant_since_s: float | None = None  # when the running compliant stop began
        self._high_torque_since_s: float | None = None  # torque beyond the trip in a free stop, since
        self._checks = 0  # ticks checked (telemetry of the supervisor, tests)
        self._estop_quick = False  # the next estop latches as a quick stop (the loop missed it)
        self._active_fault: FaultRecord | None = None
        self._active_codes: frozenset[FaultCode] | set[FaultCode] = _NO_CODES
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

    def reaction(self, code: FaultCode) -> FaultReaction:
        """How this supervisor reacts to `code`."""
        return self._reactions[code]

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
            if not self._estop_reasons.empty():
                raise CommandRejected("an emergency stop is pending: reset it first", field="enable")
            if self._state in (_STOPPED_FAULT, _QUICK_STOP_STATE) or (
                self._state is _STOPPING and self._stop_is_fault
            ):
                code = self._active_fault.code.value if self._active_fault else "fault"
                raise CommandRejected(f"fault {code} is latched: reset it first", field="enable")
            if self._state is _INHIBITED:
                raise CommandRejected(f"cannot enable: {self._prereq_reason}", field="enable")
            if self._state is _STOPPING:
                raise CommandRejected("cannot enable while stopping: wait until stopped", field="enable")
            if self._state in (_RAMPING_UP, _ACTIVE):
                raise CommandRejected("already enabled", field="enable")
            self._enable_pending = True

    def disable(self) -> None:
        """The clinician's stop: torque ramps to zero, then the power stage goes off. No fault.

        In a latched stop whose drive still runs or holds, the power stage goes off at the next tick
        (the fault stays latched)."""
        with self._lock:
            self._enable_pending = False
            if self._state in (_RAMPING_UP, _ACTIVE):
                self._disable_pending = True
            elif self._state is _STOPPED_FAULT:
                self._stopped_action = _DISABLED
                self._compliant_since_s = None

    @property
    def checks(self) -> int:
        """Ticks checked so far (any thread; the count only grows)."""
        return self._checks

    @property
    def estop_pending(self) -> bool:
        """An emergency stop was asked for and no tick has latched it yet (any thread)."""
        return not self._estop_reasons.empty()

    def escalate_pending_estop(self, wait_s: float) -> bool:
        """True if an emergency stop is still pending (no tick latched it): it then latches as a quick
        stop, matching the drive's quick stop the caller sends now. A tick holding the lock longer
        than `wait_s` counts as not ticking."""
        got = self._lock.acquire(timeout=wait_s)
        try:
            if got and self._estop_reasons.empty():
                return False
            self._estop_quick = True
            return True
        finally:
            if got:
                self._lock.release()

    def reset_fault(self) -> None:
        """Clear a latched fault once the stop is complete. Motion needs a new enable afterwards."""
        with self._lock:
            if self._state is _STOPPING and self._stop_is_fault:
                raise CommandRejected(
                    "the protective stop is still ramping the torque down: reset once stopped",
                    field="reset_fault",
                )
            if self._state not in (_STOPPED_FAULT, _QUICK_STOP_STATE):
                raise CommandRejected("no latched fault to reset", field="reset_fault")
            self._state = _INHIBITED
            self._scale = 0.0
            self._active_fault = None
            # Forget which conditions were active so a fault that persists trips again, recorded anew.
            self._active_codes = _NO_CODES
            self._enable_pending = False
            self._disable_pending = False
            self._stop_is_fault = False
            self._stopped_action = _DISABLED
            self._compliant_since_s = None
            self._high_torque_since_s = None
            self._estop_quick = False
            self._trackers = _Trackers()

    def emergency_stop(self, reason: str) -> None:
        """Highest priority, safe from any thread, never blocks: the drive quick-stops at the latest
        at the end of the tick in progress (or the next one)."""
        self._estop_reasons.put(str(reason)[:200] or "requested")

    # ----- the tick -----------------------------------------------------------------------------

    def check(self, inputs: SafetyInputs) -> SafetyOutput:
        """All checks for one tick; returns what may leave the controller."""
        with self._lock:
            now = float(self._clock())
            clock_ok = now - now == 0.0  # False for NaN and +-inf
            if clock_ok:
                self._last_now_s = now
            else:
                now = self._last_now_s
            new: list[FaultRecord] = []
            if self._pending_records:  # latched by clamp_motor_velocity_command since the last tick
                new, self._pending_records = self._pending_records, new
            estops = self._estop_reasons
            if not estops.empty():
                self._honour_estop(now, new, inputs.mode)
            conditions = self._conditions(inputs, now)
            if not clock_ok:
                conditions.append((FaultCode.NON_FINITE, (), "the supervisor clock"))
            if conditions:
                active = self._active_codes
                codes: set[FaultCode] = set()
                for code, values, detail in conditions:
                    codes.add(code)
                    if code not in active:
                        self._latch(FaultRecord.create(code, now, values, detail), inputs.mode, new)
                self._active_codes = codes
            elif self._active_codes:
                self._active_codes = _NO_CODES
            self._advance(inputs, now)
            if self._state is _STOPPED_FAULT and self._stopped_action is _RUN:
                self._watch_free_stop(inputs, now, new)
            # An emergency stop that arrived while this tick ran still wins this tick.
            if not estops.empty():
                self._honour_estop(now, new, inputs.mode)
            out = self._outputs(inputs, tuple(new) if new else _NO_RECORDS)
            self._last_sent_rpm = out.allowed_motor_velocity_rpm
            self._checks += 1
            return out

    def clamp_motor_velocity_command(self, command_rpm: float) -> float:
        """The motor velocity command that may be sent now (step 4 of the module docstring)."""
        with self._lock:
            if command_rpm - command_rpm != 0.0:  # NaN or +-inf
                record = FaultRecord.create(
                    FaultCode.NON_FINITE, self._last_now_s, (), "the motor velocity command"
                )
                self._latch(record, None, self._pending_records)
            rpm, _ = self._allowed_velocity(command_rpm)
            self._last_sent_rpm = rpm
            return rpm

    # ----- internals ------------------------------------------------------------------------------

    def _honour_estop(self, now: float, new: list[FaultRecord], mode: ControlMode) -> None:
        reasons: list[str] = []
        while True:
            try:
                reasons.append(self._estop_reasons.get_nowait())
            except queue.Empty:
                break
        reaction = _Q if self._estop_quick else None
        self._estop_quick = False
        for reason in reasons:
            self._latch(FaultRecord.create(FaultCode.EMERGENCY_STOP, now, (), reason), mode, new, reaction)

    def _watch_free_stop(self, inputs: SafetyInputs, now: float, new: list[FaultRecord]) -> None:
        """A stop whose drive still runs the torque loop: bounded in time, and a quick stop if the
        torque stays beyond the trip level (the loop itself may be what drives it)."""
        since = self._compliant_since_s
        if since is not None and now - since >= COMPLIANT_STOP_MAX_S:
            self._stopped_action = _DISABLED
            self._compliant_since_s = None
            self._high_torque_since_s = None
            return
        torque = inputs.measured_torque_nm
        trip = self._limits.measured_torque_trip_nm
        if not abs(torque) > trip:  # NaN is the NON_FINITE check's
            self._high_torque_since_s = None
            return
        high_since = self._high_torque_since_s
        if high_since is None:
            self._high_torque_since_s = now
        elif now - high_since >= COMPLIANT_STOP_TORQUE_ESCALATION_S:
            record = FaultRecord.create(
                FaultCode.TORQUE_LIMIT, now, (("measured_torque_nm", torque), ("trip_nm", trip)), reaction=_Q
            )
            self._latch(record, inputs.mode, new, _Q)

    def _latch(
        self,
        record: FaultRecord,
        mode: ControlMode | None,
        new: list[FaultRecord],
        reaction: FaultReaction | None = None,
    ) -> None:
        """`reaction`: instead of the table's (an escalation)."""
        if reaction is None:
            reaction = self._reactions[record.code]
        if record.reaction is not reaction:
            record = replace(record, reaction=reaction)
        new.append(record)
        self._log.append(record)
        self._enable_pending = False
        self._disable_pending = False
        if self._active_fault is None:
            self._active_fault = record
        if reaction is FaultReaction.QUICK_STOP:
            self._state = _QUICK_STOP_STATE
            self._scale = 0.0
            return
        if reaction is FaultReaction.POWER_OFF:
            if self._state is not _QUICK_STOP_STATE:  # never weaker than a quick stop under way
                self._state = _STOPPED_FAULT
                self._stop_is_fault = True
                self._stopped_action = _DISABLED
                self._scale = 0.0
            return
        if reaction is FaultReaction.COMPLIANT_STOP:
            if self._state in (_RAMPING_UP, _ACTIVE, _STOPPING):
                # Zero torque now; the torque loop keeps running on it (FREE) until the reset.
                self._state = _STOPPED_FAULT
                self._stop_is_fault = True
                self._stopped_action = _RUN
                self._scale = 0.0
                self._compliant_since_s = self._last_now_s
                self._high_torque_since_s = None
            elif self._state in (_INHIBITED, _READY):
                self._state = _STOPPED_FAULT
                self._stopped_action = _DISABLED
            elif record.code in _WATCHDOG_CODES and self._state is _STOPPED_FAULT:
                # Nobody is watching the free-running stop any more: end it powered off.
                self._stopped_action = _DISABLED
                self._compliant_since_s = None
            return  # already stopped (a fault latched before): that stop stands
        if self._state in (_RAMPING_UP, _ACTIVE):
            self._begin_stop(self._last_now_s)
        if self._state is _STOPPING:
            self._stop_is_fault = True
            safe = SAFE_STATE_BY_MODE[mode] if mode is not None else SafeState.HOLD
            self._stopped_action = _RUN if safe is SafeState.FREE else _HOLD
        elif self._state in (_INHIBITED, _READY):
            # Nothing was moving: stay unpowered, but latched.
            self._state = _STOPPED_FAULT
            self._stopped_action = _DISABLED

    def _begin_stop(self, now: float) -> None:
        self._state = _STOPPING
        self._ramp_t0_s = now
        self._ramp_from = self._scale

    def _advance(self, inputs: SafetyInputs, now: float) -> None:
        """Start-up gating, enable and disable requests, and the ramps."""
        verified = inputs.drive_verified
        prereqs = verified and inputs.calibration_loaded
        if not prereqs:
            if not verified:
                self._prereq_reason = "the drive is not configured and verified"
            else:
                self._prereq_reason = "the spring and backlash calibration is not loaded"
        requested = inputs.enable_requested
        edge = requested and not self._last_enable_level
        self._last_enable_level = requested
        state = self._state
        if state is _INHIBITED and prereqs:
            state = self._state = _READY
        elif state is _READY and not prereqs:
            state = self._state = _INHIBITED
        if state is _READY and (self._enable_pending or edge):
            state = self._state = _RAMPING_UP
            self._ramp_t0_s = now
            self._ramp_from = 0.0
            self._scale = 0.0
        self._enable_pending = False
        if self._disable_pending:
            if state is _RAMPING_UP or state is _ACTIVE:
                self._stop_is_fault = False
                self._begin_stop(now)
                state = _STOPPING
            self._disable_pending = False
        if state is _ACTIVE:
            return
        elapsed = now - self._ramp_t0_s
        if elapsed < 0.0:
            elapsed = 0.0
        if state is _RAMPING_UP:
            self._scale = min(1.0, self._ramp_from + elapsed / self._limits.enable_ramp_s)
            if self._scale >= 1.0:
                self._state = _ACTIVE
        elif state is _STOPPING:
            self._scale = max(0.0, self._ramp_from - elapsed / self._limits.stop_ramp_s)
            if self._scale <= 0.0:
                if self._stop_is_fault:
                    self._state = _STOPPED_FAULT
                else:
                    self._state = _READY if prereqs else _INHIBITED
        else:
            self._scale = 0.0

    def _drive_action(self) -> DriveAction:
        state = self._state
        if state is _ACTIVE or state is _RAMPING_UP or state is _STOPPING:
            return _RUN
        if state is _STOPPED_FAULT:
            return self._stopped_action
        if state is _QUICK_STOP_STATE:
            return _QUICK_STOP_ACTION
        return _DISABLED

    def _allowed_velocity(self, command_rpm: float) -> tuple[float, int]:
        if self._drive_action() is not _RUN:
            return 0.0, 0
        return clamp_motor_velocity(command_rpm, self._limits)

    def _outputs(self, inputs: SafetyInputs, new: tuple[FaultRecord, ...]) -> SafetyOutput:
        action = self._drive_action()
        state = self._state
        limits = self._limits
        if state is _ACTIVE or state is _RAMPING_UP or state is _STOPPING:
            scale = self._scale
            clamped, flags = clamp_torque(inputs.desired_torque_nm, inputs.knee_angle_rad, limits)
            torque = clamped * scale
            if scale < 1.0:
                flags |= _RAMP
        else:
            scale = 0.0
            torque = 0.0
            flags = _MOTION_INHIBITED
        if action is _RUN:
            rpm, velocity_flags = clamp_motor_velocity(inputs.motor_velocity_command_rpm, limits)
            flags |= velocity_flags
        else:
            rpm = 0.0
        # "+ 0.0": no negative zero in telemetry.
        return SafetyOutput(state, action, torque + 0.0, rpm + 0.0, scale, flags, new, self._active_fault)

    # ----- the checks -------------------------------------------------------------------------------

    def _conditions(self, inputs: SafetyInputs, now: float) -> list[_Condition]:
        """Every fault condition true this tick (recorded only on its onset)."""
        found: list[_Condition] = []
        motor_counts = inputs.motor_position_counts
        output_counts = inputs.output_position_counts
        counts_ok = type(motor_counts) is int and type(output_counts) is int
        if not counts_ok:
            m, o = _as_count(motor_counts), _as_count(output_counts)
            counts_ok = m is not None and o is not None
            if counts_ok:
                motor_counts, output_counts = int(motor_counts), int(output_counts)
        if not (counts_ok and _all_acceptable(inputs)):
            bad = _unacceptable_fields(inputs)
            if _as_count(inputs.motor_position_counts) is None:
                bad.append("motor_position_counts")
            if _as_count(inputs.output_position_counts) is None:
                bad.append("output_position_counts")
            if bad:
                found.append((FaultCode.NON_FINITE, (), ", ".join(bad)))
        verified = inputs.drive_verified
        state = self._state
        if state is _ACTIVE or state is _RAMPING_UP or state is _STOPPING:
            moving = True
        else:
            action = self._drive_action()
            moving = action is _RUN or action is _HOLD
        if moving:
            if not verified:
                found.append((FaultCode.DRIVE_NOT_VERIFIED, (), ""))
            if not inputs.calibration_loaded:
                found.append((FaultCode.CALIBRATION_LOST, (), ""))
        limits = self._limits
        # Armed whenever the drive runs the loop, in a session or in a stop that keeps it running.
        if inputs.session_active or self._drive_action() is _RUN:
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
        if not verified:
            # The bus and encoder watchdogs arm once the drive is configured and its PDOs run.
            self._trackers = _Trackers()
            return found
        self._drive_checks(inputs, found)
        if counts_ok:
            self._encoder_checks(inputs, motor_counts, output_counts, now, found)
        if inputs.calibration_loaded:
            self._sensor_checks(inputs, found)
            if not moving:
                self._trackers.spring_inconsistent = 0
            elif counts_ok and inputs.feedback_fresh:
                self._spring_check(inputs, found)
        return found

    def _drive_checks(self, inputs: SafetyInputs, found: list[_Condition]) -> None:
        limits = self._limits
        if inputs.time_since_drive_heartbeat_s > limits.drive_heartbeat_timeout_s:
            found.append(
                _cond(
                    FaultCode.DRIVE_HEARTBEAT_LOST,
                    since_s=inputs.time_since_drive_heartbeat_s,
                    timeout_s=limits.drive_heartbeat_timeout_s,
                )
            )
        if inputs.emcy_codes:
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

    def _encoder_checks(
        self, inputs: SafetyInputs, motor: int, output: int, now: float, found: list[_Condition]
    ) -> None:
        limits = self._limits
        tr = self._trackers
        if not inputs.feedback_fresh:
            tr.ticks_since_fresh += 1
            # A set is missing only once the drive has had its answer window since the SYNC: the
            # catch-up tick after a late one reads at once, before any drive could have answered.
            # (NaN waits are judged: only a measured short wait excuses a tick.)
            if not inputs.feedback_wait_s < limits.pdo_answer_window_s:
                tr.stale_ticks += 1
            if tr.stale_ticks > limits.max_stale_ticks:
                found.append(
                    _cond(
                        FaultCode.FEEDBACK_STALE,
                        stale_ticks=tr.stale_ticks,
                        limit_ticks=limits.max_stale_ticks,
                    )
                )
            return
        ticks = tr.ticks_since_fresh
        tr.stale_ticks = 0
        tr.ticks_since_fresh = 1
        rpm = inputs.motor_velocity_rpm
        prev_rpm = tr.prev_motor_rpm
        tr.prev_motor_rpm = rpm
        tr.motor_accel_rad_per_s2 = (
            math.nan
            if prev_rpm is None
            else (rpm - prev_rpm) * _RAD_PER_S_PER_RPM / (ticks * limits.loop_period_s)
        )
        prev_motor, prev_output = tr.prev_motor_counts, tr.prev_output_counts
        tr.prev_motor_counts, tr.prev_output_counts = motor, output
        if prev_motor is None or prev_output is None:
            return
        d_motor = (motor - prev_motor + 0x80000000) % 0x100000000 - 0x80000000  # int32 wrap
        d_output = (output - prev_output + 0x80000000) % 0x100000000 - 0x80000000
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

    def _spring_check(self, inputs: SafetyInputs, found: list[_Condition]) -> None:
        """A spring that carries the torque the encoders report needs the motor to push it there.

        While the motor turns the worm wheel into the loaded spring (velocity and torque of one sign),
        the motor's torque through the gear must at least balance the spring: k_t i - J_m dw_m/dt
        >= tau_l / N (CEP 2015 eq. 6-8; gear friction only adds to the current, so this holds for any
        worm-gear efficiency). A broken spring leaves only friction and inertia: the motor-side torque
        stays near zero while the encoders still show the deflection the loop asked for, which no
        other check can see when the leg is held. Rotor inertia is taken out with the velocity
        difference between fresh samples; the 50 Hz filter on the torque estimate and the drive's
        averaging are covered by the fraction (0.5 of the lossless bound) and by needing
        `spring_check_samples` consecutive loading samples short of it.
        """
        limits = self._limits
        tr = self._trackers
        accel = tr.motor_accel_rad_per_s2
        if accel != accel:
            return  # no velocity difference yet
        rpm = inputs.motor_velocity_rpm
        torque = inputs.measured_torque_nm
        if not (
            abs(torque) >= limits.spring_check_min_torque_nm
            and rpm * torque > 0.0
            and abs(rpm) >= limits.spring_check_min_speed_rpm
        ):
            return  # not loading the spring: nothing to compare (unloading may be self-locked)
        motor_nm = MOTOR_TORQUE_CONSTANT_NM_PER_A * inputs.motor_current_a - MOTOR_SIDE_INERTIA_KG_M2 * accel
        motor_side_nm = GEAR_RATIO * motor_nm if torque > 0.0 else -GEAR_RATIO * motor_nm
        required_nm = limits.spring_check_fraction * abs(torque)
        if motor_side_nm >= required_nm:
            tr.spring_inconsistent = 0
            return
        tr.spring_inconsistent += 1
        if tr.spring_inconsistent >= limits.spring_check_samples:
            found.append(
                _cond(
                    FaultCode.SPRING_TORQUE_MISMATCH,
                    measured_torque_nm=torque,
                    motor_side_torque_nm=motor_side_nm,
                    current_a=inputs.motor_current_a,
                    samples=tr.spring_inconsistent,
                    required_nm=required_nm,
                )
            )

    def _sensor_checks(self, inputs: SafetyInputs, found: list[_Condition]) -> None:
        limits = self._limits
        torque = inputs.measured_torque_nm
        if abs(torque) > limits.measured_torque_trip_nm and torque - torque == 0.0:
            found.append(
                _cond(
                    FaultCode.TORQUE_LIMIT, measured_torque_nm=torque, trip_nm=limits.measured_torque_trip_nm
                )
            )
        knee = inputs.knee_angle_rad
        if knee - knee == 0.0:  # finite
            if not (
                limits.device_knee_min_rad - limits.device_range_margin_rad
                <= knee
                <= limits.device_knee_max_rad + limits.device_range_margin_rad
            ):
                found.append(
                    _cond(
                        FaultCode.KNEE_OUT_OF_DEVICE_RANGE,
                        knee_angle_rad=knee,
                        min_rad=limits.device_knee_min_rad,
                        max_rad=limits.device_knee_max_rad,
                    )
                )
            elif not (
                limits.knee_min_rad - limits.patient_range_margin_rad
                <= knee
                <= limits.knee_max_rad + limits.patient_range_margin_rad
            ):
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
        if abs(velocity) > limits.knee_speed_limit_rad_per_s and velocity - velocity == 0.0:
            found.append(
                _cond(
                    FaultCode.KNEE_VELOCITY_LIMIT,
                    knee_velocity_rad_per_s=velocity,
                    limit_rad_per_s=limits.knee_speed_limit_rad_per_s,
                )
            )
        deflection = inputs.deflection_rad
        if (
            not limits.deflection_min_rad <= deflection <= limits.deflection_max_rad
            and deflection - deflection == 0.0
        ):
            found.append(
                _cond(
                    FaultCode.DEFLECTION_IMPLAUSIBLE,
                    deflection_rad=deflection,
                    min_rad=limits.deflection_min_rad,
                    max_rad=limits.deflection_max_rad,
                )
            )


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
        + inputs.motor_current_a
        + inputs.motor_velocity_rpm
    )
    if total - total != 0.0:
        return False
    # "Time since" may be +inf (never heard); NaN and -inf are refused.
    a = inputs.time_since_drive_heartbeat_s
    b = inputs.time_since_console_s
    c = inputs.time_since_backend_s
    d = inputs.feedback_wait_s
    return a == a and b == b and c == c and d == d and -_INF not in (a, b, c, d)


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
