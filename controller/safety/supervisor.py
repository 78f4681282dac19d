"""The safety supervisor: every check, every tick, before the command leaves the controller.

Pure and tick-level: it reads the clock it was given and the `SafetyInputs` of the tick, and returns
what may be sent. It does no I/O; the caller maps `SafetyOutput.drive_action` onto the controlword
and sends the allowed motor velocity.

Use per tick, in this order:
1. the control chain computes the desired torque tau_d;
2. ``out = supervisor.check(inputs)`` with that tau_d;
3. the torque controller runs on ``out.allowed_torque_nm``;
4. ``omega = supervisor.clamp_motor_velocity_command(omega_m_d)`` [rad/s] is what the drive layer
   sends, in the drive's units. (A caller that already has the velocity command may put it in the
   inputs and use ``out.allowed_motor_velocity_rad_per_s`` instead of step 4.)

Faults latch: once stopped, motion resumes only after `reset_fault()` and a new enable, and the
torque then returns through a ramp of `limits.enable_ramp_s` (at least 1 s).

The tick path is written for its cost (it runs up to 1000 times a second in Python): inputs and
outputs are named tuples rather than frozen dataclasses (whose construction costs several
microseconds here), each check is evaluated once with plain comparisons, and a fault record, its
values and its message are built only on the tick a fault latches.
"""

from __future__ import annotations

import queue
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import replace

from controller.errors import CommandRejected
from controller.modes import ControlMode
from controller.safety.checks import tick_conditions
from controller.safety.clamps import clamp_motor_velocity, clamp_torque
from controller.safety.compliant_stop import COMPLIANT_STOP_MAX_S, TorquePushWatch
from controller.safety.conditions import Condition
from controller.safety.encoder_watch import Trackers
from controller.safety.faults import REACTIONS, FaultCode, FaultReaction, FaultRecord
from controller.safety.limits import SafetyLimits
from controller.safety.states import (
    SAFE_STATE_BY_MODE,
    DriveAction,
    LimitFlag,
    SafeState,
    SafetyState,
)
from controller.safety.tick_io import SafetyInputs, SafetyOutput

# SafetyInputs and SafetyOutput are the supervisor's own interface: importable from here too.
__all__ = [
    "COMPLIANT_STOP_MAX_S",
    "SafetyInputs",
    "SafetyOutput",
    "SafetySupervisor",
]

_Q = FaultReaction.QUICK_STOP
_WATCHDOG_CODES = frozenset({FaultCode.CONSOLE_LOST, FaultCode.BACKEND_LOST})
_RAMP = int(LimitFlag.RAMP)
_MOTION_INHIBITED = int(LimitFlag.MOTION_INHIBITED)
_FAULT_LOG_LENGTH = 256
_NO_RECORDS: tuple[FaultRecord, ...] = ()
_NO_CODES: frozenset[FaultCode] = frozenset()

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
        self._push_watch = TorquePushWatch()  # torque beyond the trip in a free stop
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
        self._last_sent_rad_per_s = 0.0
        self._trackers = Trackers()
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
            self._push_watch.reset()
            self._estop_quick = False
            self._trackers = Trackers()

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
            self._last_sent_rad_per_s = out.allowed_motor_velocity_rad_per_s
            self._checks += 1
            return out

    def clamp_motor_velocity_command(self, command_rad_per_s: float) -> float:
        """The motor velocity command that may be sent now (step 4 of the module docstring)."""
        with self._lock:
            if command_rad_per_s - command_rad_per_s != 0.0:  # NaN or +-inf
                record = FaultRecord.create(
                    FaultCode.NON_FINITE, self._last_now_s, (), "the motor velocity command"
                )
                self._latch(record, None, self._pending_records)
            velocity, _ = self._allowed_velocity(command_rad_per_s)
            self._last_sent_rad_per_s = velocity
            return velocity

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
        torque pushes beyond the trip level (the loop itself may be what drives it; compliant_stop.py)."""
        since = self._compliant_since_s
        if since is not None and now - since >= COMPLIANT_STOP_MAX_S:
            self._stopped_action = _DISABLED
            self._compliant_since_s = None
            self._push_watch.reset()
            return
        torque = inputs.measured_torque_nm
        trip = self._limits.measured_torque_trip_nm
        if self._push_watch.escalates(now, torque, inputs.knee_velocity_rad_per_s, trip):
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
                self._begin_free_stop(self._last_now_s)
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

    def _begin_free_stop(self, now: float) -> None:
        """A latched stop whose drive runs the zero-torque loop: `_watch_free_stop` bounds it from now."""
        self._compliant_since_s = now
        self._push_watch.reset()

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
                    if self._stopped_action is _RUN:  # a free safe state: bounded as a compliant stop
                        self._begin_free_stop(now)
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

    def _allowed_velocity(self, command_rad_per_s: float) -> tuple[float, int]:
        if self._drive_action() is not _RUN:
            return 0.0, 0
        return clamp_motor_velocity(command_rad_per_s, self._limits)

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
            velocity, velocity_flags = clamp_motor_velocity(inputs.motor_velocity_command_rad_per_s, limits)
            flags |= velocity_flags
        else:
            velocity = 0.0
        # "+ 0.0": no negative zero in telemetry.
        return SafetyOutput(
            state, action, torque + 0.0, velocity + 0.0, scale, flags, new, self._active_fault
        )

    # ----- the checks -------------------------------------------------------------------------------

    def _conditions(self, inputs: SafetyInputs, now: float) -> list[Condition]:
        """Every fault condition true this tick (recorded only on its onset)."""
        state = self._state
        action = self._drive_action()
        ramping = state is _ACTIVE or state is _RAMPING_UP or state is _STOPPING
        moving = ramping or action is _RUN or action is _HOLD
        found = tick_conditions(
            inputs, self._limits, self._trackers, moving, action is _RUN, self._last_sent_rad_per_s, now
        )
        if not inputs.drive_verified:
            # The bus and encoder watchdogs arm once the drive is configured and its PDOs run.
            self._trackers = Trackers()
        return found
