"""`SimulatedEpos`: a Maxon EPOS 24/5 as a CANopen node (canopen.LocalNode on epos24.eds).

What canopen's LocalNode gives: an SDO server on the object dictionary, PDO map objects, an EMCY
producer. What it does not do, and this module adds: range checks with the right SDO aborts, TPDOs
sent on SYNC and RPDOs applied on SYNC, NMT reset with boot-up, a heartbeat producer and consumer on
the simulated clock, the CiA 402 state machine driving the power stage and velocity set-point of a
`DrivePhysics`, drive-side current and velocity limits, EMCY with EPOS error codes, error history, and
fault injection.

Time: every timer reads the injected clock `now()`. `advance(dt_s)` steps the physics and the timers
by dt_s (tests step it; the fake clock must move by the same dt); `run_realtime()` does the same
against the wall clock in the simulator process.
"""

from __future__ import annotations

import logging
import math
import random
import struct
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from enum import Enum
from typing import Any, Protocol, cast, runtime_checkable

import can
import canopen
from canopen import objectdictionary
from canopen.sdo.exceptions import SdoAbortedError

from controller.contract.enums import SimFault
from controller.device import epos_objects as obj
from controller.device.cia402 import POWERED_STATES, DriveState, StatusBit, apply_command, statusword_bits
from controller.device.drive_profile import EPOS24, MAX_CURRENT, MOTOR_RATED_CURRENT, DriveProfile
from controller.device.epos_objects import EposErrorCode, OperationMode
from controller.device.identity import mark_simulated
from controller.device.sim_bus import FaultyNetwork, LinkFaults
from controller.device.torque_sensor import SimulatedTorqueSensor
from controller.errors import CommandRejected, ConfigurationError
from controller.modes import PatientBehaviour
from controller.plant.interface import DrivePhysics
from controller.plant.patient import STANDING_BEHAVIOURS, Patient, make_patient, patient_parameters

logger = logging.getLogger(__name__)

Clock = Callable[[], float]

# SDO abort codes (CiA 301).
ABORT_UNSUPPORTED_ACCESS = 0x06010000
ABORT_READ_ONLY = 0x06010002
ABORT_NOT_IN_OD = 0x06020000
ABORT_NOT_MAPPABLE = 0x06040041
ABORT_PDO_TOO_LONG = 0x06040042
ABORT_PARAMETER_INCOMPATIBLE = 0x06040043
ABORT_VALUE_RANGE = 0x06090030
ABORT_VALUE_TOO_HIGH = 0x06090031
ABORT_VALUE_TOO_LOW = 0x06090032
ABORT_DEVICE_STATE = 0x08000022


class NmtState(int, Enum):
    """NMT states with their heartbeat codes (CiA 301)."""

    INITIALISING = 0
    STOPPED = 4
    OPERATIONAL = 5
    PRE_OPERATIONAL = 127


#: `value` of a fault injected without one.
_DEFAULT_VALUE: dict[SimFault, float] = {
    SimFault.DROP_FRAMES: 0.2,
    SimFault.DELAY_FRAMES: 0.005,
    SimFault.MOTOR_ENCODER_JUMPING: 500.0,
    SimFault.OUTPUT_ENCODER_JUMPING: 50.0,
}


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

    def set_thigh_angle(self, thigh_angle_rad: float) -> None: ...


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
#: How often `run_realtime` advances between SYNCs (timers: heartbeat producer and consumer), s.
REALTIME_PERIOD_S = 0.002
#: Time constant of the "averaged" objects 0x2027 / 0x2028, s.
AVERAGING_TIME_CONSTANT_S = 0.01


#: The objects `_publish_objects` writes from the drive's state.
_MEASURED_OBJECTS = frozenset(
    (
        obj.STATUSWORD,
        obj.POSITION_ACTUAL,
        obj.VELOCITY_ACTUAL,
        obj.VELOCITY_DEMAND,
        obj.CURRENT_ACTUAL,
        obj.OUTPUT_ENCODER_OBJECT,
        obj.CURRENT_ACTUAL_AVERAGED,
        obj.VELOCITY_ACTUAL_AVERAGED,
    )
)


@dataclass(frozen=True, slots=True)
class SimStatus:
    nmt_state: str
    drive_state: str
    power_stage_on: bool
    error_code: int  # newest active error, 0 when none
    error_name: str
    faults_injected: tuple[str, ...]
    velocity_demand_rpm: float
    motor_velocity_rpm: float
    motor_position_counts: int
    output_position_counts: int
    current_a: float
    heartbeat_consumer_ok: bool
    sim_time_s: float
    #: The simulated patient's behaviour; "" for another model (an imposed test motion) or none.
    patient_behaviour: str
    #: The simulator's wall clock (time.time()) when it read this status: an observer in another
    #: process times the drive by it, not by when the reply reached it (late on a loaded machine).
    unix_time_s: float = 0.0
    #: Ground truth of the physics, for observers that must not trust the controller (the stop
    #: reactions bench): the spring's torque on the knee and the knee angle; NaN if the physics
    #: has no spring or leg.
    spring_torque_nm: float = math.nan
    knee_angle_rad: float = math.nan

    def as_dict(self) -> dict[str, Any]:
        return {name: getattr(self, name) for name in self.__slots__}


class SimulatedEpos:
    """The simulated EPOS 24/5 on a CAN bus.

    `bus` is any python-can bus (virtual in tests, the remote server's channel in the simulator
    process). The node owns `physics`; call `start()` once, then `advance()` or `run_realtime()`.
    """

    def __init__(
        self,
        bus: can.BusABC,
        physics: DrivePhysics,
        *,
        node_id: int = 1,
        clock: Clock = time.monotonic,
        drive_rate_hz: float = 1000.0,
        seed: int = 0,
        torque_sensor_node_id: int = 0,
        profile: DriveProfile = EPOS24,
        present_as_real_drive: bool = False,
    ) -> None:
        if not 1 <= node_id <= 127:
            raise ConfigurationError(f"node_id={node_id} must lie in 1..127")
        if not 100.0 <= drive_rate_hz <= 20000.0:
            raise ConfigurationError(f"drive_rate_hz={drive_rate_hz} must lie in [100, 20000] Hz")
        self._clock = clock
        self._physics = physics
        self._patient: object = getattr(physics, "patient", None)  # whose behaviour STATUS names
        # The drive updates set-point and supervision at this rate (the EPOS velocity loop runs at
        # 1 kHz); the physics may sub-step further inside `step`.
        self._physics_dt_s = 1.0 / drive_rate_hz
        self._rng = random.Random(seed)
        self._lock = threading.RLock()
        self.network = FaultyNetwork(bus, clock, seed)
        self.network.NOTIFIER_CYCLE = 0.1  # a short receive timeout: shutdown in 0.1 s, not 1 s
        # canopen's own annotations are partial; the node is used through its documented API only.
        self.profile = profile
        self._node: Any = cast(Any, canopen.LocalNode(node_id, str(profile.eds_path())))
        self._od_vars: dict[tuple[int, int], objectdictionary.ODVariable] = {}
        if present_as_real_drive:
            # Test-only (`genu sim --test-only-present-as-real-drive`): the node keeps the identity of
            # its EDS (maxon's vendor id, "EPOS", serial 0), as a real drive answers, so that tests can
            # show what the backend refuses on a real device (docs/safety.md, "The device says what it is").
            logger.warning("this simulated drive presents itself as a real drive (test-only)")
        else:
            mark_simulated(self._node)  # says on the bus that it is the simulator (identity.py)
        self.network.add_node(self._node)
        # NMT and heartbeat run on the simulated clock here, not on canopen's wall-clock threads.
        self.network.unsubscribe(0, self._node.nmt.on_command)
        self._node._write_callbacks.remove(self._node.nmt.on_write)
        self._node.add_write_callback(self._on_write)
        # The measured objects are written when read (SDO, `value()`) and at each SYNC before the
        # TPDOs sample them, not after every 1 ms drive step: that write was two thirds of a step.
        self._node.add_read_callback(self._on_read)
        self._sampling_tpdos = False
        self._realtime_last_s: float | None = None  # while run_realtime runs: the last advance's time
        # CiA 301: a node in STOPPED answers no SDO (only NMT and heartbeat): the server is gated.
        self.network.unsubscribe(self._node.sdo.rx_cobid, self._node.sdo.on_request)
        self.network.subscribe(self._node.sdo.rx_cobid, self._on_sdo_request)
        self.network.subscribe(0, self._on_nmt)
        self._sync_cob_id = 0x80
        self.network.subscribe(self._sync_cob_id, self._on_sync)
        for rpdo in self._node.rpdo.map.values():
            rpdo.add_callback(self._on_rpdo)
        # The bench's reference torque sensor, a node of its own on this bus (device/torque_sensor.py).
        self._torque_sensor: SimulatedTorqueSensor | None = None
        if torque_sensor_node_id:
            if torque_sensor_node_id == node_id or not isinstance(physics, TorqueTruthPhysics):
                raise ConfigurationError(
                    f"torque_sensor_node_id={torque_sensor_node_id}: needs its own node id and "
                    "physics that know the true spring torque"
                )
            truth = physics
            self._torque_sensor = SimulatedTorqueSensor(
                self.network, torque_sensor_node_id, lambda: truth.true_spring_torque_nm
            )
        self._rpdo_pending: set[int] = set()
        self._tpdo_last: dict[int, bytes] = {}  # event-driven TPDOs: the data each sent last
        self._event_tpdos: list[Any] = []  # enabled TPDOs of type 254/255, found at each PDO reload
        # 0x606C's step in rpm (0: as measured), kept current by writes to 0x2008 / 0x2210.
        self._velocity_step_rpm = 0.0
        self._velocity_step_dirty = True
        self._pdo_dirty = True
        self._sync_count = 0

        self.nmt_state = NmtState.INITIALISING
        self.drive_state = DriveState.NOT_READY_TO_SWITCH_ON
        self._controlword = 0
        self._demand_rpm = 0.0
        self._limited = False
        self._power_on = False
        self._active_errors: list[EposErrorCode] = []
        self._over_current_s = 0.0
        self._current_avg_a = 0.0
        self._velocity_avg_rpm = 0.0
        self._sim_time_s = 0.0
        self._faults: dict[SimFault, float] = {}
        self._frozen_motor: int | None = None
        self._frozen_output: int | None = None
        self._hb_period_s = 0.0
        self._hb_next_s = 0.0
        self._consumer_node = 0
        self._consumer_time_s = 0.0
        self._consumer_last_s: float | None = None
        self._consumer_cob: int | None = None
        self._consumer_tripped = False

    # ------------------------------------------------------------------ lifecycle

    @property
    def node_id(self) -> int:
        return int(self._node.id)

    @property
    def node(self) -> Any:
        """The canopen LocalNode (object dictionary, data store, callbacks), for tests and tools."""
        return self._node

    def start(self) -> None:
        """Power on: boot-up message, pre-operational, CiA 402 'switch on disabled'."""
        if self.network.bus is not None and self.network.notifier is None:
            self.network.connect()
        with self._lock:
            self._boot(reset_application=True)

    def close(self) -> None:
        with self._lock:
            self._set_power(False)
        self.network.disconnect()

    def advance(self, dt_s: float) -> None:
        """Step physics and drive by dt_s (in physics sub-steps), then the clock-driven timers."""
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise ValueError(f"dt_s={dt_s} must be finite and >= 0")
        with self._lock:
            remaining = dt_s
            while remaining > 1e-12:
                step = min(self._physics_dt_s, remaining)
                self._step_drive(step)
                remaining -= step
            self._timers()
            if self._event_tpdos or self._pdo_dirty:  # SYNC-only mappings skip this
                self._send_event_tpdos()
        self.network.release_due()

    def run_realtime(self, stop: threading.Event, period_s: float = REALTIME_PERIOD_S) -> None:
        """Advance against the injected clock (wall time in the simulator process) until `stop` is
        set: at each SYNC, before the drive answers it, and every `period_s` for the timers between.

        The physics still steps at the drive rate inside `advance`; only the thread wakes less often
        than once per step (each wake-up cost more CPU than the step itself).
        """
        with self._lock:
            self._realtime_last_s = self._clock()
        next_tick = self._clock()
        try:
            while not stop.is_set():
                next_tick += period_s
                delay = next_tick - self._clock()
                if delay > 0.0:
                    stop.wait(delay)
                if self._clock() - next_tick > 0.1:  # the process was starved: no catching up in a burst
                    next_tick = self._clock()
                self._advance_realtime()
        finally:
            with self._lock:
                self._realtime_last_s = None

    def _advance_realtime(self) -> None:
        """Advance to the clock's present (the time since the last advance, in drive steps)."""
        with self._lock:
            last = self._realtime_last_s
            if last is None:
                return
            now = self._clock()
            if now > last:
                self.advance(now - last)
                self._realtime_last_s = now

    # ------------------------------------------------------------------ trainee and test actions

    def inject(self, fault: SimFault, value: float | None = None) -> None:
        """Start a fault; `value` as SimFault documents. Drive-detected faults raise EMCY at once."""
        if value is None:
            value = _DEFAULT_VALUE.get(fault, 1.0)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise CommandRejected(f"fault value {value!r} must be a finite number", field="value")
        if fault is SimFault.DROP_FRAMES and not 0.0 <= value <= 1.0:
            raise CommandRejected(f"drop probability {value} must lie in [0, 1]", field="value")
        if fault is SimFault.DELAY_FRAMES and not 0.0 <= value <= 1.0:
            raise CommandRejected(f"frame delay {value} s must lie in [0, 1] s", field="value")
        if fault is SimFault.SPRING_BREAK and not isinstance(self._physics, SpringBreakablePhysics):
            raise CommandRejected("this physics cannot simulate a spring break", field="fault")
        with self._lock:
            self._faults[fault] = float(value)
            self._apply_link_faults()
            if fault is SimFault.MOTOR_ENCODER_FROZEN:
                self._frozen_motor = self._physics.motor_position_counts
                self._raise_error(EposErrorCode.POSITION_SENSOR)
            elif fault is SimFault.MOTOR_ENCODER_JUMPING:
                self._raise_error(EposErrorCode.POSITION_SENSOR)
            elif fault is SimFault.OUTPUT_ENCODER_FROZEN:
                self._frozen_output = self._physics.output_position_counts
                self._raise_error(EposErrorCode.AUXILIARY_POSITION_SENSOR)
            elif fault is SimFault.OUTPUT_ENCODER_JUMPING:
                self._raise_error(EposErrorCode.AUXILIARY_POSITION_SENSOR)
            elif fault is SimFault.OVER_CURRENT:
                self._raise_error(EposErrorCode.OVER_CURRENT)
            elif fault is SimFault.FOLLOWING_ERROR:
                self._raise_error(EposErrorCode.FOLLOWING_ERROR)
            elif fault is SimFault.CAN_OVERRUN:
                self._raise_error(EposErrorCode.CAN_OVERRUN)
            elif fault is SimFault.SPRING_BREAK:
                assert isinstance(self._physics, SpringBreakablePhysics)
                self._physics.inject_spring_break()

    def clear(self, fault: SimFault | None = None) -> None:
        """Stop one injected fault (or all). Drive errors stay until a fault reset, as on the EPOS."""
        with self._lock:
            cleared = list(self._faults) if fault is None else [fault]
            for item in cleared:
                self._faults.pop(item, None)
                if item is SimFault.SPRING_BREAK and isinstance(self._physics, SpringBreakablePhysics):
                    self._physics.clear_faults()
            if SimFault.MOTOR_ENCODER_FROZEN not in self._faults:
                self._frozen_motor = None
            if SimFault.OUTPUT_ENCODER_FROZEN not in self._faults:
                self._frozen_output = None
            self._apply_link_faults()

    def set_patient_behaviour(
        self, behaviour: PatientBehaviour, params: Mapping[str, float] | None = None
    ) -> None:
        if not isinstance(self._physics, PatientPhysics):
            raise CommandRejected("this physics has no simulated patient", field="behaviour")
        try:
            patient = make_patient(behaviour, patient_parameters(behaviour, params) if params else None)
        except ConfigurationError as exc:
            raise CommandRejected(str(exc), field="params") from None
        if behaviour in STANDING_BEHAVIOURS and isinstance(self._physics, PosturePhysics):
            self.set_thigh_angle(0.0)  # a treadmill walker stands
        self.set_patient(patient)

    def set_patient(self, patient: Patient) -> None:
        """Any patient model, e.g. the drive that imposes a test motion (plant.patient)."""
        if not isinstance(self._physics, PatientPhysics):
            raise CommandRejected("this physics has no simulated patient", field="behaviour")
        with self._lock:
            self._physics.set_patient(patient)
            self._patient = patient

    def set_thigh_angle(self, thigh_angle_rad: float) -> None:
        """The patient's posture: thigh from vertical, rad (0 standing, pi/2 seated)."""
        if not isinstance(self._physics, PosturePhysics):
            raise CommandRejected("this physics has no simulated leg", field="thigh_angle_rad")
        if not (math.isfinite(thigh_angle_rad) and 0.0 <= thigh_angle_rad <= math.pi / 2):
            raise CommandRejected(
                f"thigh_angle_rad={thigh_angle_rad}: must lie in [0, {math.pi / 2:.4f}] rad",
                field="thigh_angle_rad",
            )
        with self._lock:
            self._physics.set_thigh_angle(thigh_angle_rad)

    def status(self) -> SimStatus:
        with self._lock:
            newest = self._active_errors[-1] if self._active_errors else EposErrorCode.NO_ERROR
            return SimStatus(
                nmt_state=self.nmt_state.name,
                drive_state=self.drive_state.value,
                power_stage_on=self._power_on,
                error_code=int(newest),
                error_name=newest.name,
                faults_injected=tuple(f.value for f in self._faults),
                velocity_demand_rpm=self._demand_rpm,
                motor_velocity_rpm=float(self._physics.motor_velocity_rpm),
                motor_position_counts=self._motor_counts(),
                output_position_counts=self._output_counts(),
                current_a=self._current_a(),
                heartbeat_consumer_ok=not self._consumer_tripped,
                sim_time_s=self._sim_time_s,
                unix_time_s=time.time(),
                patient_behaviour=self._patient_behaviour(),
                spring_torque_nm=(
                    float(self._physics.true_spring_torque_nm)
                    if isinstance(self._physics, TorqueTruthPhysics)
                    else math.nan
                ),
                knee_angle_rad=float(getattr(self._physics, "true_knee_angle_rad", math.nan)),
            )

    def _patient_behaviour(self) -> str:
        behaviour = getattr(self._patient, "behaviour", None)
        return behaviour.value if isinstance(behaviour, PatientBehaviour) else ""

    def value(self, address: obj.ObjectAddress) -> Any:
        """An object's current value, decoded (for tests and the status endpoint)."""
        with self._lock:
            return self._read(address)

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
        return self._od_var(index, subindex).decode_raw(self._raw(index, subindex))

    def _store(self, address: obj.ObjectAddress, value: int) -> None:
        """Set a value from the drive side (no SDO checks: the drive may write read-only objects)."""
        index, subindex = address
        var = self._od_var(index, subindex)
        self._node.data_store.setdefault(index, {})[subindex] = var.encode_raw(value)

    # ------------------------------------------------------------------ bus callbacks (notifier thread)

    def _on_sdo_request(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if self.nmt_state is NmtState.STOPPED:
            return  # silence, as the drive: the client times out
        self._node.sdo.on_request(can_id, data, timestamp)

    def _on_write(self, index: int, subindex: int, od: objectdictionary.ODVariable, data: bytes) -> None:
        with self._lock:
            value: Any = od.decode_raw(data)
            if od.data_type in objectdictionary.NUMBER_TYPES:
                if od.max is not None and value > od.max:
                    raise SdoAbortedError(ABORT_VALUE_TOO_HIGH)
                if od.min is not None and value < od.min:
                    raise SdoAbortedError(ABORT_VALUE_TOO_LOW)
            self._check_against_other_objects(index, subindex, value)
            if index == 0x2008:
                self._update_velocity_step(misc=value)  # the callback runs before the value is stored
            elif (index, subindex) == obj.ENCODER_PULSES_PER_REV:
                self._update_velocity_step(pulses=value)
            if index == 0x6040:
                new_state = apply_command(self.drive_state, value, self._controlword)
                self._controlword = value
                self._enter(new_state)
            elif index == 0x6060:
                if value not in self.profile.mode_values:
                    raise SdoAbortedError(ABORT_VALUE_RANGE)
                self._store(obj.MODES_OF_OPERATION_DISPLAY, value)
            elif index == 0x1016 and subindex == 1:
                self._configure_consumer(value)
            elif index == 0x1017:
                self._hb_period_s = value / 1000.0
                self._hb_next_s = self._clock() + self._hb_period_s
            elif index == 0x1003 and subindex == 0:
                if value != 0:
                    raise SdoAbortedError(ABORT_VALUE_RANGE)
                for sub in range(1, 6):
                    self._store((0x1003, sub), 0)
            elif index == 0x1005:
                self.network.unsubscribe(self._sync_cob_id, self._on_sync)
                self._sync_cob_id = value & 0x7FF
                self.network.subscribe(self._sync_cob_id, self._on_sync)
            elif obj.RPDO_COMM_BASE <= index < obj.RPDO_MAP_BASE + obj.PDO_COUNT or (
                obj.TPDO_COMM_BASE <= index < obj.TPDO_MAP_BASE + obj.PDO_COUNT
            ):
                self._check_pdo_write(index, subindex, value)
                self._pdo_dirty = True

    def _check_against_other_objects(self, index: int, subindex: int, value: int) -> None:
        """Limits the EPOS checks at write against other objects (docs/epos24.md)."""
        if index in (0x206B, 0x60FF) and abs(value) > int(self._read(obj.MAX_PROFILE_VELOCITY)):
            raise SdoAbortedError(ABORT_VALUE_TOO_HIGH)
        if (index, subindex) == obj.OUTPUT_CURRENT_LIMIT and value > 2 * int(
            self._read(obj.CONTINUOUS_CURRENT_LIMIT)
        ):
            raise SdoAbortedError(ABORT_VALUE_TOO_HIGH)

    def _read_optional(self, address: obj.ObjectAddress, default: int) -> int:
        """An object this dictionary may lack (epos24.eds has no 0x605A / 0x6007): the drive's fixed
        behaviour then."""
        try:
            return int(self._read(address))
        except KeyError:
            return default

    def _check_pdo_write(self, index: int, subindex: int, value: int) -> None:
        """CiA 301: the mapping may change only while the PDO is disabled; entries must be mappable."""
        if index & 0xFF >= obj.PDO_COUNT or index & 0x0F00 not in (0x0600, 0x0A00):
            return
        comm = (index - 0x200, 1)
        if not self._read(comm) & obj.PDO_DISABLED_BIT:
            raise SdoAbortedError(ABORT_PARAMETER_INCOMPATIBLE)
        if subindex == 0:
            total_bits = 0
            for sub in range(1, value + 1):
                entry = self._read((index, sub))
                total_bits += entry & 0xFF
            if total_bits > 64:
                raise SdoAbortedError(ABORT_PDO_TOO_LONG)
        elif value:
            target_index, target_sub, bits = value >> 16, (value >> 8) & 0xFF, value & 0xFF
            try:
                var = self._od_var(target_index, target_sub)
            except KeyError as exc:
                raise SdoAbortedError(ABORT_NOT_MAPPABLE) from exc
            if not var.pdo_mappable or bits != len(var):
                raise SdoAbortedError(ABORT_NOT_MAPPABLE)

    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        command, target = struct.unpack_from("BB", data)
        if target not in (0, self.node_id):
            return
        with self._lock:
            if command == 0x01:
                if self.nmt_state is NmtState.OPERATIONAL:
                    return  # CiA 301: start while operational changes nothing (no PDO reload)
                self._reload_pdos()
                self._tpdo_last.clear()
                self._set_nmt(NmtState.OPERATIONAL)
            elif command == 0x02:
                self._leave_operational()
                self._set_nmt(NmtState.STOPPED)
            elif command == 0x80:
                self._leave_operational()
                self._set_nmt(NmtState.PRE_OPERATIONAL)
            elif command == 0x81:
                self._boot(reset_application=True)
            elif command == 0x82:
                self._leave_operational()
                self._boot(reset_application=False)

    def _on_read(self, index: int, subindex: int, od: objectdictionary.ODVariable) -> None:
        """Before a measured object is read, write the present values (then the store answers)."""
        if (index, subindex) in _MEASURED_OBJECTS and not self._sampling_tpdos:
            with self._lock:
                self._publish_objects()

    def _on_rpdo(self, pdo_map: Any) -> None:
        with self._lock:
            if self.nmt_state is not NmtState.OPERATIONAL or not pdo_map.enabled:
                return  # CiA 301: PDOs only in OPERATIONAL
            ttype = pdo_map.trans_type
            if ttype is not None and ttype >= obj.TRANSMISSION_EVENT_MANUFACTURER:
                self._apply_rpdo(pdo_map)  # asynchronous: acts on receipt
            else:
                self._rpdo_pending.add(id(pdo_map))

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._lock:
            self._advance_realtime()  # in real time: the state answering this SYNC is the present one
            if self.nmt_state is not NmtState.OPERATIONAL:
                return
            if self._pdo_dirty:
                self._reload_pdos()
            self._sync_count += 1
            # CiA 301: synchronous RPDOs received before this SYNC take effect now, then TPDOs sample.
            for rpdo in self._node.rpdo.map.values():
                pending = id(rpdo) in self._rpdo_pending and rpdo.enabled
                if pending and rpdo.trans_type is not None and rpdo.trans_type <= 240:
                    self._apply_rpdo(rpdo)
            self._rpdo_pending.clear()
            self._publish_objects()
            self._sampling_tpdos = True  # published just now: the read callback need not again
            try:
                for tpdo in self._node.tpdo.map.values():
                    ttype = tpdo.trans_type
                    due = ttype is not None and 1 <= ttype <= 240 and self._sync_count % ttype == 0
                    if tpdo.enabled and due:
                        for var in tpdo.map:
                            var.set_data(self._raw(var.index, var.subindex))
                        tpdo.transmit()
            finally:
                self._sampling_tpdos = False
            if self._torque_sensor is not None:
                self._torque_sensor.on_sync()

    def _send_event_tpdos(self) -> None:
        """Transmission type 254/255: a TPDO goes out when its mapped data change (CiA 301 7.2.2)."""
        if self.nmt_state is not NmtState.OPERATIONAL:
            return
        if self._pdo_dirty:
            self._reload_pdos()
        if not self._event_tpdos:
            return
        self._publish_objects()  # the comparison is with the present values
        self._sampling_tpdos = True
        try:
            for tpdo in self._event_tpdos:
                for var in tpdo.map:
                    var.set_data(self._raw(var.index, var.subindex))
                data = bytes(tpdo.data)
                if self._tpdo_last.get(id(tpdo)) != data:
                    self._tpdo_last[id(tpdo)] = data
                    tpdo.transmit()
        finally:
            self._sampling_tpdos = False

    def _reload_pdos(self) -> None:
        """Read the PDO configuration from the dictionary (after SDO changes) and subscribe RPDOs."""
        self._node.tpdo.read()
        self._node.rpdo.read()
        self._pdo_dirty = False
        self._event_tpdos = [
            tpdo
            for tpdo in self._node.tpdo.map.values()
            if tpdo.enabled and (tpdo.trans_type or 0) >= obj.TRANSMISSION_EVENT_MANUFACTURER
        ]

    def _apply_rpdo(self, rpdo: Any) -> None:
        expected = (rpdo.length + 7) // 8
        if len(rpdo.data) != expected:
            # Shorter or longer than its mapping: the PDO is not applied (EPOS "CAN PDO length error").
            self._raise_error(EposErrorCode.CAN_PDO_LENGTH)
            return
        for var in rpdo.map:
            try:
                self._node.set_data(var.index, var.subindex, var.get_data(), check_writable=True)
            except SdoAbortedError as exc:
                # A PDO cannot be refused like an SDO: the drive keeps the old value (EPOS behaviour).
                logger.info("RPDO value for 0x%04X:%02X refused (0x%08X)", var.index, var.subindex, exc.code)

    # ------------------------------------------------------------------ NMT and heartbeat

    def _set_nmt(self, state: NmtState) -> None:
        self.nmt_state = state

    def _boot(self, *, reset_application: bool) -> None:
        """Reset node (application too) or reset communication, then boot-up and pre-operational."""
        store = self._node.data_store
        for index in list(store):
            if (reset_application or 0x1000 <= index < 0x2000) and index not in (0x1001, 0x1003):
                del store[index]
        self._velocity_step_dirty = True  # back to the dictionary's defaults
        if reset_application:
            self._set_power(False)
            self._active_errors.clear()
            self._controlword = 0
            self.drive_state = DriveState.SWITCH_ON_DISABLED
            self._store(obj.MODES_OF_OPERATION_DISPLAY, self.profile.velocity_mode)
        self.network.unsubscribe(self._sync_cob_id, self._on_sync)
        self._sync_cob_id = 0x80
        self.network.subscribe(self._sync_cob_id, self._on_sync)
        self._configure_consumer(0)
        self._hb_period_s = 0.0
        self._pdo_dirty = True
        self._sync_count = 0
        self._rpdo_pending.clear()
        self._tpdo_last.clear()
        self.nmt_state = NmtState.INITIALISING
        self.network.send_message(0x700 + self.node_id, bytes([0]))
        self.nmt_state = NmtState.PRE_OPERATIONAL
        self._publish_objects()

    def _configure_consumer(self, entry: int) -> None:
        if self._consumer_cob is not None:
            self.network.unsubscribe(self._consumer_cob, self._on_consumer_heartbeat)
            self._consumer_cob = None
        self._consumer_node = (entry >> 16) & 0xFF
        self._consumer_time_s = (entry & 0xFFFF) / 1000.0
        self._consumer_last_s = None  # CiA 301: monitoring starts with the first heartbeat received
        self._consumer_tripped = False
        if 1 <= self._consumer_node <= 127 and self._consumer_time_s > 0.0:
            self._consumer_cob = 0x700 + self._consumer_node
            self.network.subscribe(self._consumer_cob, self._on_consumer_heartbeat)

    def _on_consumer_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._lock:
            self._consumer_last_s = self._clock()
            self._consumer_tripped = False

    def _timers(self) -> None:
        now = self._clock()
        if self._hb_period_s > 0.0 and now >= self._hb_next_s:
            self.network.send_message(0x700 + self.node_id, bytes([self.nmt_state.value]))
            self._hb_next_s = max(self._hb_next_s + self._hb_period_s, now)
        last = self._consumer_last_s
        if last is not None and not self._consumer_tripped and now - last > self._consumer_time_s:
            self._consumer_tripped = True
            # The simulator's log says how late the master was, for whoever reads the trip.
            logger.warning("controller heartbeat missing for %.1f ms: EMCY 0x8130", (now - last) * 1e3)
            self._master_lost()

    def _leave_operational(self) -> None:
        if self.drive_state is DriveState.OPERATION_ENABLED:
            self._master_lost()

    def _master_lost(self) -> None:
        """0x6007 abort connection option code (CiA 402), for a lapsed heartbeat consumer as for NMT:
        1 fault (EMCY 0x8130, fault reaction), 2 disable voltage, 3 quick stop, 0 nothing. A drive
        not enabled records the error (nothing moves either way)."""
        option = self._read_optional(obj.ABORT_CONNECTION_OPTION_CODE, 1)
        if option == 1 or self.drive_state is not DriveState.OPERATION_ENABLED:
            self._raise_error(EposErrorCode.CAN_LIFE_GUARD)
        elif option == 2:
            self._enter(DriveState.SWITCH_ON_DISABLED)
        elif option == 3:
            self._enter(DriveState.QUICK_STOP_ACTIVE)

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

    def _publish_objects(self) -> None:
        """Refresh the objects a TPDO or an SDO read reports."""

        def clamp(value: float, bits: int) -> int:
            top = (1 << (bits - 1)) - 1
            return max(-top - 1, min(top, round(value)))

        if self._velocity_step_dirty:
            self._velocity_step_dirty = False
            self._update_velocity_step()
        self._store(obj.STATUSWORD, self._statusword())
        self._store(obj.POSITION_ACTUAL, clamp(self._motor_counts(), 32))
        # A frozen motor encoder also freezes the velocity the drive derives from it.
        velocity = 0.0 if self._frozen_motor is not None else self._physics.motor_velocity_rpm
        self._store(obj.VELOCITY_ACTUAL, clamp(self._as_measured_rpm(velocity), 32))
        self._store(obj.VELOCITY_DEMAND, clamp(self._demand_rpm, 32))
        profile = self.profile
        per_mille = profile.current_in_per_mille
        current_scale = 1e6 / float(self._read(MOTOR_RATED_CURRENT)) if per_mille else 1000.0
        self._store(obj.CURRENT_ACTUAL, clamp(self._current_a() * current_scale, 16))
        self._store(profile.knee_encoder, clamp(self._output_counts(), 32))
        if not profile.current_in_per_mille:  # maxon's averaged objects
            self._store(obj.CURRENT_ACTUAL_AVERAGED, clamp(self._current_avg_a * 1000.0, 16))
            self._store(obj.VELOCITY_ACTUAL_AVERAGED, clamp(self._velocity_avg_rpm, 32))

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

    def _apply_link_faults(self) -> None:
        faults = LinkFaults()
        if SimFault.DROP_FRAMES in self._faults:
            p = self._faults[SimFault.DROP_FRAMES]
            faults = replace(faults, drop_tx_probability=p, drop_rx_probability=p)
        if SimFault.DELAY_FRAMES in self._faults:
            faults = replace(faults, tx_delay_s=self._faults[SimFault.DELAY_FRAMES])
        if SimFault.BUS_SILENCE in self._faults:
            faults = replace(faults, silent=True)
        self.network.faults = faults
