"""The simulated EPOS's CANopen side beyond canopen's LocalNode: SDO writes checked with the EPOS's
aborts, NMT with boot-up, RPDOs applied and TPDOs sent on SYNC (or on change), and the heartbeat
producer and consumer on the simulated clock."""

from __future__ import annotations

import logging
import math
import struct
import threading
from abc import abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum
from typing import Any

from canopen import objectdictionary
from canopen.sdo.exceptions import SdoAbortedError

from controller.device import epos_objects as obj
from controller.device.cia402 import DriveState, apply_command
from controller.device.epos_objects import EposErrorCode
from controller.device.pdo_layout import pdo_layout
from controller.device.sim_bus import FaultyNetwork
from controller.device.sim_drive_model import _MEASURED_OBJECTS, SimDriveModel
from controller.device.torque_sensor import SimulatedTorqueSensor
from controller.errors import ConfigurationError

logger = logging.getLogger("controller.device.sim_node")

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

#: With an event-driven TPDO (type 254/255) enabled, run_realtime compares its data this often, s.
EVENT_TPDO_PERIOD_S = 0.002
#: A missed heartbeat is one older than the consumer time (CiA 301): looked for just past it, s.
_TIMER_SLACK_S = 1e-4


class NmtState(int, Enum):
    """NMT states with their heartbeat codes (CiA 301)."""

    INITIALISING = 0
    STOPPED = 4
    OPERATIONAL = 5
    PRE_OPERATIONAL = 127


@dataclass(frozen=True, slots=True)
class SyncTpdo:
    """A synchronous TPDO as mapped at the last PDO reload: its objects and one struct for its data.

    canopen sets a PDO's data one variable at a time (a lookup, bit arithmetic and a debug log line
    each); a byte-aligned mapping (pdo_layout.py) is packed into the PdoMap's data in one call, and
    canopen's `transmit` sends it. Any other mapping goes through canopen's variables."""

    pdo: Any  # canopen PdoMap
    transmission_type: int  # 1-240: every so many SYNCs
    addresses: tuple[obj.ObjectAddress, ...]
    layout: struct.Struct | None

    @classmethod
    def of(cls, pdo: Any) -> SyncTpdo:
        try:
            layout: struct.Struct | None = pdo_layout(pdo)
        except (ConfigurationError, KeyError):  # not byte-aligned, or a type without a struct
            layout = None
        addresses = tuple((var.index, var.subindex) for var in pdo.map)
        return cls(pdo, int(pdo.trans_type), addresses, layout)

    def fill(self, values: list[Any]) -> None:
        """Set the PDO's data from the mapped objects' values, in mapping order."""
        if self.layout is not None:
            self.layout.pack_into(self.pdo.data, 0, *values)
            return
        for var, value in zip(self.pdo.map, values, strict=True):
            var.set_data(var.od.encode_raw(value))


class SimCanopenNode(SimDriveModel):
    """The CANopen side of SimulatedEpos (its base class), over the drive side."""

    network: FaultyNetwork
    nmt_state: NmtState
    _lock: threading.RLock
    _clock: Callable[[], float]
    _sampling_tpdos: bool
    _sync_cob_id: int
    _sync_count: int
    _rpdo_pending: set[int]
    _tpdo_last: dict[int, bytes]
    _event_tpdos: list[Any]
    _sync_tpdos: list[SyncTpdo]
    _pdo_dirty: bool
    _torque_sensor: SimulatedTorqueSensor | None
    _realtime_last_s: float | None
    _hb_period_s: float
    _hb_next_s: float
    _consumer_node: int
    _consumer_time_s: float
    _consumer_last_s: float | None
    _consumer_cob: int | None
    _consumer_tripped: bool

    @abstractmethod
    def _advance_realtime(self) -> None:
        """Advance to the clock's present while run_realtime runs (SimulatedEpos)."""

    @property
    def node_id(self) -> int:
        return int(self._node.id)

    # ------------------------------------------------------------------ bus callbacks (notifier thread)

    def _on_sdo_request(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if self.nmt_state is NmtState.STOPPED:
            return  # silence, as the drive: the client times out
        with self._lock:
            self._advance_realtime()  # an upload reads the present state, as on the drive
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
            due = [t for t in self._sync_tpdos if self._sync_count % t.transmission_type == 0]
            if due:
                # The present values, taken once for every TPDO this SYNC sends.
                measured = self._measured_values()
                for sampled in due:
                    values = [measured[a] if a in measured else self._read(a) for a in sampled.addresses]
                    sampled.fill(values)
                    sampled.pdo.transmit()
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
        self._sync_tpdos = [
            SyncTpdo.of(tpdo)
            for tpdo in self._node.tpdo.map.values()
            if tpdo.enabled and tpdo.trans_type is not None and 1 <= tpdo.trans_type <= 240
        ]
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

    def _next_advance_s(self, idle_s: float) -> float:
        """When run_realtime must next advance, on the clock: `idle_s` after the last advance
        (EVENT_TPDO_PERIOD_S with an event-driven TPDO enabled) or at the first timer's instant."""
        last = self._realtime_last_s
        if last is None:
            return -math.inf
        wake = last + (min(idle_s, EVENT_TPDO_PERIOD_S) if self._event_tpdos else idle_s)
        if self._hb_period_s > 0.0 and self._hb_next_s < wake:
            wake = self._hb_next_s
        seen = self._consumer_last_s
        if seen is not None and not self._consumer_tripped:
            wake = min(wake, seen + self._consumer_time_s + _TIMER_SLACK_S)
        return min(wake, self.network.next_due_s())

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
