"""The simulated EPOS's drive side: its object dictionary as the drive reads and writes it, the
CiA 402 power stage and velocity set-point driving a `DrivePhysics`, the current and velocity limits,
the errors with their EMCY and fault reactions, and the measured objects the PDOs report."""

from __future__ import annotations

import random
from collections.abc import Callable
from enum import Enum
from typing import Any, Protocol, runtime_checkable

from canopen import objectdictionary

from controller.contract.enums import SimFault
from controller.device import epos_objects as obj
from controller.device.cia402 import POWERED_STATES, DriveState, StatusBit, statusword_bits
from controller.device.drive_profile import (
    ADDITIONAL_POSITION_ACTUAL,
    MAX_CURRENT,
    MOTOR_RATED_CURRENT,
    DriveProfile,
)
from controller.device.epos_objects import EposErrorCode, OperationMode
from controller.plant.interface import DrivePhysics
from controller.plant.patient import Patient


@runtime_checkable
class CurrentLimitedPhysics(Protocol):
    """Physics whose inner loop can saturate the motor current (the drive's current limit)."""

    def set_current_limit_a(self, limit_a: float, peak_a: float | None = None) -> None: ...


@runtime_checkable
class SpringBreakablePhysics(Protocol):
    """Physics that can lose its spring (SimulatedOrthosis); `clear_faults` repairs it."""

    def inject_spring_break(self) -> None: ...

    def clear_faults(self) -> None: ...


@runtime_checkable
class PatientPhysics(Protocol):
    """Physics with a simulated patient on the leg (SimulatedOrthosis)."""

    def set_patient(self, patient: Patient) -> None: ...


@runtime_checkable
class PosturePhysics(Protocol):
    """Physics with the patient's thigh orientation as a setting (SimulatedOrthosis)."""

    def set_thigh_angle(self, thigh_angle_rad: float, over_s: float = 0.0) -> None: ...

    @property
    def thigh_angle_rad(self) -> float: ...


@runtime_checkable
class TorqueTruthPhysics(Protocol):
    """Physics that knows the true spring torque on the knee (the simulated torque sensor reads it)."""

    @property
    def true_spring_torque_nm(self) -> float: ...


class FaultReaction(Enum):
    QUICK_STOP_RAMP = "quick_stop_ramp"  # fault reaction active: ramp down, then power off
    DISABLE_VOLTAGE = "disable_voltage"  # power off at once


_REACTION: dict[EposErrorCode, FaultReaction] = {
    EposErrorCode.OVER_CURRENT: FaultReaction.DISABLE_VOLTAGE,
    EposErrorCode.POSITION_SENSOR: FaultReaction.DISABLE_VOLTAGE,
    EposErrorCode.AUXILIARY_POSITION_SENSOR: FaultReaction.DISABLE_VOLTAGE,
    EposErrorCode.FOLLOWING_ERROR: FaultReaction.QUICK_STOP_RAMP,
    EposErrorCode.CAN_LIFE_GUARD: FaultReaction.QUICK_STOP_RAMP,
    EposErrorCode.CAN_OVERRUN: FaultReaction.QUICK_STOP_RAMP,
    EposErrorCode.CAN_PDO_LENGTH: FaultReaction.QUICK_STOP_RAMP,
}

#: Injected faults the drive itself detects, and the error each raises again after a fault reset.
_DETECTED: dict[SimFault, EposErrorCode] = {
    SimFault.MOTOR_ENCODER_FROZEN: EposErrorCode.POSITION_SENSOR,
    SimFault.MOTOR_ENCODER_JUMPING: EposErrorCode.POSITION_SENSOR,
    SimFault.OUTPUT_ENCODER_FROZEN: EposErrorCode.AUXILIARY_POSITION_SENSOR,
    SimFault.OUTPUT_ENCODER_JUMPING: EposErrorCode.AUXILIARY_POSITION_SENSOR,
    SimFault.OVER_CURRENT: EposErrorCode.OVER_CURRENT,
}

#: Peak current above the output current limit for this long trips over-current (the EPOS power stage).
OVER_CURRENT_TRIP_S = 0.01
#: Hardware over-current trips this far above the configured output current limit.
OVER_CURRENT_FACTOR = 1.5
#: Velocity below which a ramp counts as finished, rpm.
STANDSTILL_RPM = 1.0

#: Time constant of the "averaged" objects 0x2027 / 0x2028, s.
AVERAGING_TIME_CONSTANT_S = 0.01


#: The objects `_measured_values` gives from the drive's state (and `_publish_objects` stores).
_MEASURED_OBJECTS = frozenset(
    (
        obj.STATUSWORD,
        obj.POSITION_ACTUAL,
        obj.VELOCITY_ACTUAL,
        obj.VELOCITY_DEMAND,
        obj.CURRENT_ACTUAL,
        obj.OUTPUT_ENCODER_OBJECT,
        ADDITIONAL_POSITION_ACTUAL,  # the CiA 402 drive's knee encoder
        obj.CURRENT_ACTUAL_AVERAGED,
        obj.VELOCITY_ACTUAL_AVERAGED,
    )
)


def _clamp(value: float, bits: int) -> int:
    """Rounded into a signed integer object of `bits` bits."""
    top = (1 << (bits - 1)) - 1
    return max(-top - 1, min(top, round(value)))


class SimDriveModel:
    """The drive side of SimulatedEpos (its base class), on the state SimulatedEpos sets up."""

    profile: DriveProfile
    drive_state: DriveState
    _node: Any
    _od_vars: dict[tuple[int, int], objectdictionary.ODVariable]
    #: Settings as `_read` last decoded them, with the stored bytes (None: the default) they came from.
    _decoded: dict[tuple[int, int], tuple[bytes | None, Any]]
    _physics: DrivePhysics
    _rng: random.Random
    _controlword: int
    _demand_rpm: float
    _limited: bool
    _power_on: bool
    #: The drive's clock when the power stage last switched off; None while it is on.
    _power_off_at_s: float | None
    #: While `advance` steps: the clock's instant at the end of the drive step being simulated.
    _step_end_s: float | None
    _clock: Callable[[], float]
    _active_errors: list[EposErrorCode]
    _over_current_s: float
    _current_avg_a: float
    _velocity_avg_rpm: float
    _sim_time_s: float
    _faults: dict[SimFault, float]
    _frozen_motor: int | None
    _frozen_output: int | None
    _velocity_step_rpm: float
    _velocity_step_dirty: bool

    # ------------------------------------------------------------------ object dictionary helpers

    def _od_var(self, index: int, subindex: int) -> objectdictionary.ODVariable:
        key = (index, subindex)
        var = self._od_vars.get(key)
        if var is None:  # the dictionary does not change: each entry is looked up once
            entry = self._node.object_dictionary[index]
            var = entry if isinstance(entry, objectdictionary.ODVariable) else entry[subindex]
            self._od_vars[key] = var
        return var

    def _raw(self, index: int, subindex: int) -> bytes:
        """An object's bytes as LocalNode.get_data gives them, without its read callbacks: the only
        one is `_on_read`, which acts on the measured objects alone. The drive step reads several
        settings every 1 ms, and the lookups through get_data were a large part of its CPU time."""
        stored = self._node.data_store.get(index)
        if stored is not None:
            raw: bytes | None = stored.get(subindex)
            if raw is not None:
                return raw
        data: bytes = self._node.get_data(index, subindex)  # the EDS value or default
        return data

    def _read(self, address: obj.ObjectAddress) -> Any:
        index, subindex = address
        if address in _MEASURED_OBJECTS:  # through get_data: its read callback publishes them first
            return self._od_var(index, subindex).decode_raw(self._node.get_data(index, subindex))
        # The drive step reads its settings every 1 ms and they seldom change: each is decoded once
        # per stored value. A write stores a new bytes object (and the cache holds the old one, so
        # no new one can reuse its identity); None stands for the dictionary's default.
        stored = self._node.data_store.get(index)
        raw: bytes | None = None if stored is None else stored.get(subindex)
        cached = self._decoded.get(address)
        if cached is not None and cached[0] is raw:
            return cached[1]
        value = self._od_var(index, subindex).decode_raw(self._raw(index, subindex))
        self._decoded[address] = (raw, value)
        return value

    def _store(self, address: obj.ObjectAddress, value: int) -> None:
        """Set a value from the drive side (no SDO checks: the drive may write read-only objects)."""
        index, subindex = address
        var = self._od_var(index, subindex)
        self._node.data_store.setdefault(index, {})[subindex] = var.encode_raw(value)

    def _read_optional(self, address: obj.ObjectAddress, default: int) -> int:
        """An object this dictionary may lack (epos24.eds has no 0x605A / 0x6007): the drive's fixed
        behaviour then."""
        try:
            return int(self._read(address))
        except KeyError:
            return default

    # ------------------------------------------------------------------ errors

    def _raise_error(self, code: EposErrorCode) -> None:
        """Record the error (0x1001, 0x1003), send EMCY and start the fault reaction."""
        if code not in self._active_errors:
            self._active_errors.append(code)
        register = 0
        for active in self._active_errors:
            register |= obj.error_register_bits(active)
        self._store(obj.ERROR_REGISTER, register)
        count = int(self._read(obj.ERROR_HISTORY_COUNT))
        history = [int(self._read((0x1003, sub))) for sub in range(1, 6)]
        history = [int(code), *history[:4]]
        for sub, entry in enumerate(history, start=1):
            self._store((0x1003, sub), entry)
        self._store(obj.ERROR_HISTORY_COUNT, min(count + 1, 5))
        self._node.emcy.cob_id = int(self._read(obj.EMCY_COB_ID)) & 0x7FF
        self._node.emcy.send(int(code), register, b"")
        if self.drive_state in (DriveState.FAULT, DriveState.FAULT_REACTION_ACTIVE):
            if _REACTION.get(code) is FaultReaction.DISABLE_VOLTAGE:
                self._enter(DriveState.FAULT)
            return
        if _REACTION.get(code, FaultReaction.QUICK_STOP_RAMP) is FaultReaction.DISABLE_VOLTAGE:
            self._enter(DriveState.FAULT)
        elif self.drive_state in POWERED_STATES:
            self._enter(DriveState.FAULT_REACTION_ACTIVE)
        else:
            self._enter(DriveState.FAULT)

    # ------------------------------------------------------------------ drive model

    def _enter(self, state: DriveState) -> None:
        if state is DriveState.SWITCH_ON_DISABLED and self.drive_state is DriveState.FAULT:
            self._active_errors.clear()
            self._store(obj.ERROR_REGISTER, 0)
            self._node.emcy.send(0, 0, b"")  # EMCY "error reset / no error" (CiA 301)
            self.drive_state = state
            self._store(obj.STATUSWORD, self._statusword())
            for fault, code in _DETECTED.items():
                if fault in self._faults:  # the cause is still there: the drive faults again at once
                    self._raise_error(code)
                    return
        if state is DriveState.OPERATION_ENABLED and self.drive_state is not DriveState.QUICK_STOP_ACTIVE:
            self._demand_rpm = 0.0
        self.drive_state = state
        self._set_power(state in POWERED_STATES)
        self._store(obj.STATUSWORD, self._statusword())

    def _set_power(self, on: bool) -> None:
        if not on:
            self._demand_rpm = 0.0
            self._physics.set_target_velocity_rpm(0.0)
        if on != self._power_on:
            self._power_on = on
            # The instant the drive step simulates (a step advanced late, with others, still stamps
            # its own); outside a step (an SDO, a fault injected), when the drive code runs.
            at_s = self._step_end_s
            self._power_off_at_s = None if on else (self._clock() if at_s is None else at_s)
            self._physics.set_power_stage(on)
            if on and isinstance(self._physics, CurrentLimitedPhysics):
                # Like the EPOS current controller: continuous limit 0x6410.1, output limit 0x6410.2.
                self._physics.set_current_limit_a(self._continuous_limit_a(), self._output_limit_a())

    def _statusword(self) -> int:
        word = statusword_bits(self.drive_state) | StatusBit.REMOTE
        if self._limited:
            word |= StatusBit.INTERNAL_LIMIT_ACTIVE
        if self._power_on and abs(self._physics.motor_velocity_rpm - self._demand_rpm) < 10.0:
            word |= StatusBit.TARGET_REACHED
        return int(word)

    def _ramp(self, target_rpm: float, rate_rpm_per_s: float, dt_s: float) -> float:
        step = rate_rpm_per_s * dt_s
        delta = target_rpm - self._demand_rpm
        return target_rpm if abs(delta) <= step else self._demand_rpm + (step if delta > 0 else -step)

    def _step_drive(self, dt_s: float) -> None:
        state = self.drive_state
        limit_rpm = float(self._read(obj.MAX_PROFILE_VELOCITY))
        self._limited = False
        if state is DriveState.OPERATION_ENABLED:
            mode = int(self._read(obj.MODES_OF_OPERATION_DISPLAY))
            if mode == self.profile.velocity_mode:
                demand = float(self._read(self.profile.velocity_setpoint))
            elif mode == OperationMode.PROFILE_VELOCITY:
                target = float(self._read(obj.TARGET_VELOCITY))
                rising = abs(target) > abs(self._demand_rpm)
                rate = float(self._read(obj.PROFILE_ACCELERATION if rising else obj.PROFILE_DECELERATION))
                if self._controlword & 0x100:  # halt bit
                    target = 0.0
                demand = self._ramp(target, rate, dt_s)
            else:
                demand = 0.0  # accepted like the drive, but not simulated: the motor is held at rest
            if abs(demand) > limit_rpm:
                self._limited = True
                demand = limit_rpm if demand > 0 else -limit_rpm
            self._demand_rpm = demand
        elif state in (DriveState.QUICK_STOP_ACTIVE, DriveState.FAULT_REACTION_ACTIVE):
            self._demand_rpm = self._ramp(0.0, float(self._read(obj.QUICK_STOP_DECELERATION)), dt_s)
            if self._demand_rpm == 0.0:
                if state is DriveState.FAULT_REACTION_ACTIVE:
                    self._enter(DriveState.FAULT)
                elif self._read_optional(obj.QUICK_STOP_OPTION_CODE, 2) in (1, 2, 3, 4):
                    self._enter(DriveState.SWITCH_ON_DISABLED)
        if self._power_on:
            self._physics.set_target_velocity_rpm(self._demand_rpm)
        self._physics.step(dt_s)
        self._sim_time_s += dt_s
        self._supervise_current(dt_s)
        alpha = min(1.0, dt_s / AVERAGING_TIME_CONSTANT_S)
        self._current_avg_a += alpha * (self._current_a() - self._current_avg_a)
        self._velocity_avg_rpm += alpha * (self._physics.motor_velocity_rpm - self._velocity_avg_rpm)

    def _supervise_current(self, dt_s: float) -> None:
        # The current controller holds the current at the output limit; the over-current error is
        # the hardware protection beyond it (a short, or a current controller that lost control).
        peak_a = OVER_CURRENT_FACTOR * self._output_limit_a()
        if self._power_on and abs(self._physics.current_a) > peak_a:
            self._over_current_s += dt_s
            if self._over_current_s >= OVER_CURRENT_TRIP_S:
                self._raise_error(EposErrorCode.OVER_CURRENT)
        else:
            self._over_current_s = 0.0

    def _current_a(self) -> float:
        if SimFault.OVER_CURRENT in self._faults and self._power_on:
            return 2.0 * OVER_CURRENT_FACTOR * self._output_limit_a()
        return float(self._physics.current_a) if self._power_on else 0.0

    def _motor_counts(self) -> int:
        if self._frozen_motor is not None:
            return self._frozen_motor
        counts = int(self._physics.motor_position_counts)
        jump = self._faults.get(SimFault.MOTOR_ENCODER_JUMPING)
        if jump is not None:
            counts += int(self._rng.choice((-1, 1)) * jump * self._rng.random())
        return counts

    def _output_counts(self) -> int:
        if self._frozen_output is not None:
            return self._frozen_output
        counts = int(self._physics.output_position_counts)
        jump = self._faults.get(SimFault.OUTPUT_ENCODER_JUMPING)
        if jump is not None:
            counts += int(self._rng.choice((-1, 1)) * jump * self._rng.random())
        return counts

    def _measured_values(self) -> dict[obj.ObjectAddress, int]:
        """The objects a TPDO or an SDO read reports, from the drive's present state."""
        if self._velocity_step_dirty:
            self._velocity_step_dirty = False
            self._update_velocity_step()
        # A frozen motor encoder also freezes the velocity the drive derives from it.
        velocity = 0.0 if self._frozen_motor is not None else self._physics.motor_velocity_rpm
        profile = self.profile
        per_mille = profile.current_in_per_mille
        current_scale = 1e6 / float(self._read(MOTOR_RATED_CURRENT)) if per_mille else 1000.0
        values = {
            obj.STATUSWORD: self._statusword(),
            obj.POSITION_ACTUAL: _clamp(self._motor_counts(), 32),
            obj.VELOCITY_ACTUAL: _clamp(self._as_measured_rpm(velocity), 32),
            obj.VELOCITY_DEMAND: _clamp(self._demand_rpm, 32),
            obj.CURRENT_ACTUAL: _clamp(self._current_a() * current_scale, 16),
            profile.knee_encoder: _clamp(self._output_counts(), 32),
        }
        if not per_mille:  # maxon's averaged objects
            values[obj.CURRENT_ACTUAL_AVERAGED] = _clamp(self._current_avg_a * 1000.0, 16)
            values[obj.VELOCITY_ACTUAL_AVERAGED] = _clamp(self._velocity_avg_rpm, 32)
        return values

    def _publish_objects(self) -> None:
        """Store the measured objects for an SDO read or an event-driven TPDO."""
        for address, value in self._measured_values().items():
            self._store(address, value)

    def _continuous_limit_a(self) -> float:
        if self.profile.current_in_per_mille:
            return float(self._read(MOTOR_RATED_CURRENT)) / 1000.0
        return float(self._read(obj.CONTINUOUS_CURRENT_LIMIT)) / 1000.0

    def _output_limit_a(self) -> float:
        """The current controller's limit: 0x6410:02 (EPOS) or 0x6073 per mille of 0x6075 (CiA 402)."""
        if self.profile.current_in_per_mille:
            return float(self._read(MAX_CURRENT)) * float(self._read(MOTOR_RATED_CURRENT)) / 1e6
        return float(self._read(obj.OUTPUT_CURRENT_LIMIT)) / 1000.0

    def _as_measured_rpm(self, velocity_rpm: float) -> float:
        """0x606C as the EPOS measures it: without 0x2008 bit 3, from the count difference per ms
        (steps of 1 qc/ms, 14.6 rpm at 4096 qc/rev); with it, from the pulse time (1 rpm steps)."""
        step = self._velocity_step_rpm
        return round(velocity_rpm / step) * step if step else velocity_rpm

    def _update_velocity_step(self, *, misc: int | None = None, pulses: int | None = None) -> None:
        step = 0.0
        if self.profile.velocity_quantised_per_ms:
            misc = int(self._read(obj.MISCELLANEOUS_CONFIGURATION)) if misc is None else misc
            pulses = int(self._read(obj.ENCODER_PULSES_PER_REV)) if pulses is None else pulses
            if not misc & obj.MISC_MEASURE_MAIN_SPEED_EXACTLY:
                step = obj.velocity_step_rpm(4 * pulses)
        self._velocity_step_rpm = step
