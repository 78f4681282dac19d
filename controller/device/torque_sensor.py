"""The external reference torque sensor of the spring calibration (CEP 2015 sec. 3.1: an ATI Gamma
SI-65-5 on the bench), as a CANopen node of its own on the drive's bus.

Why a node on the same bus, and not an analog input of the EPOS: the EPOS 24/5 analog inputs are
0-5 V, 12 bit, and the TPDO1/TPDO2 layout the master maps at boot is full (64 bits each), so a third
TPDO and a voltage-to-torque scaling would be needed on the drive; a strain-gauge amplifier with a
CANopen interface (CiA 404 measuring-device profile) reports the torque in N m itself. Sending it
as a synchronous TPDO (transmission type 1) samples the sensor on the controller's own SYNC, so each
reading belongs to the same tick as the encoders. The node is configured and checked by SDO before
the loop starts; in the loop only its TPDO is read, never waiting.

Objects (CiA 404 as Genu uses it; check the amplifier's own EDS on the bench): 0x1000 device type
(profile 404), 0x1800 / 0x1A00 TPDO1 communication and mapping, 0x6130:1 AI input process value,
REAL32 in N m, positive flexing the knee (the `torque_sensor_scale_nm` setting turns a sensor
mounted the other way, or one that reports another unit).

On the simulator `SimulatedTorqueSensor` is a canopen LocalNode on the simulated EPOS's bus that
answers each SYNC with the ground-truth spring torque of the simulated orthosis.
"""

from __future__ import annotations

import math
import struct
import threading
import time
from collections.abc import Callable
from typing import Any, cast

import canopen
from canopen import objectdictionary
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from controller.errors import ConfigurationError, DriveConfigurationMismatch, DriveTimeout

#: CiA 404 device type: profile number in the low 16 bits.
DEVICE_TYPE_CIA404 = 0x00000194
#: AI input process value, channel 1 (REAL32, N m).
TORQUE_PV_INDEX, TORQUE_PV_SUBINDEX = 0x6130, 1
#: A reading older than this (several SYNC periods at 100 Hz or faster) is not used.
DEFAULT_MAX_AGE_S = 0.05


def _var(name: str, index: int, subindex: int, data_type: int, default: float, *, writable: bool) -> Any:
    var: Any = objectdictionary.ODVariable(name, index, subindex)
    var.data_type = data_type
    var.access_type = "rw" if writable else "ro"
    var.default = default
    var.pdo_mappable = index >= 0x6000
    return var


def sensor_dictionary(node_id: int) -> Any:
    """The object dictionary both ends share (the bench amplifier's EDS would replace it)."""
    if not 1 <= node_id <= 127:
        raise ConfigurationError(f"torque_sensor_node_id={node_id}: must lie in 1..127")
    od: Any = objectdictionary.ObjectDictionary()  # type: ignore[no-untyped-call]
    od.node_id = node_id
    u8, u32, real32 = objectdictionary.UNSIGNED8, objectdictionary.UNSIGNED32, objectdictionary.REAL32
    od.add_object(_var("Device type", 0x1000, 0, u32, DEVICE_TYPE_CIA404, writable=False))
    od.add_object(_var("Error register", 0x1001, 0, u8, 0, writable=False))
    comm = objectdictionary.ODRecord("TPDO 1 communication parameter", 0x1800)
    comm.add_member(_var("Highest sub-index", 0x1800, 0, u8, 2, writable=False))
    comm.add_member(_var("COB-ID", 0x1800, 1, u32, 0x180 + node_id, writable=True))
    comm.add_member(_var("Transmission type", 0x1800, 2, u8, 1, writable=True))  # every SYNC
    od.add_object(comm)
    mapping = objectdictionary.ODRecord("TPDO 1 mapping parameter", 0x1A00)
    mapping.add_member(_var("Number of mapped objects", 0x1A00, 0, u8, 1, writable=True))
    entry = (TORQUE_PV_INDEX << 16) | (TORQUE_PV_SUBINDEX << 8) | 32
    mapping.add_member(_var("Mapped object 1", 0x1A00, 1, u32, entry, writable=True))
    od.add_object(mapping)
    pv = objectdictionary.ODArray("AI input PV", TORQUE_PV_INDEX)
    pv.add_member(_var("Number of channels", TORQUE_PV_INDEX, 0, u8, 1, writable=False))
    pv.add_member(_var("AI input PV 1", TORQUE_PV_INDEX, TORQUE_PV_SUBINDEX, real32, 0.0, writable=False))
    od.add_object(pv)
    return od


class SimulatedTorqueSensor:
    """The sensor on the simulator: a LocalNode whose TPDO1 carries `truth()` on every SYNC."""

    def __init__(self, network: Any, node_id: int, truth: Callable[[], float]) -> None:
        self._truth = truth
        # canopen's own annotations are partial; the node is used through its documented API only.
        self._node: Any = cast(Any, canopen.LocalNode(node_id, sensor_dictionary(node_id)))
        network.add_node(self._node)
        self._node.tpdo.read(from_od=True)
        self._pdo = self._node.tpdo[1]

    def on_sync(self) -> None:
        """Sample the torque and send it (called by the simulated drive on each SYNC)."""
        value = float(self._truth())
        self._node.set_data(TORQUE_PV_INDEX, TORQUE_PV_SUBINDEX, struct.pack("<f", value))
        self._pdo.map[0].raw = value
        self._pdo.transmit()


class TorqueSensorReader:
    """The controller's end: checks the sensor by SDO at start, then keeps its newest TPDO value."""

    def __init__(
        self,
        network: Any,
        node_id: int,
        *,
        scale_nm: float = 1.0,
        max_age_s: float = DEFAULT_MAX_AGE_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not (math.isfinite(scale_nm) and scale_nm != 0.0 and abs(scale_nm) <= 1000.0):
            raise ConfigurationError(
                f"torque_sensor_scale_nm={scale_nm}: must be finite, non-zero and within ±1000"
            )
        self._scale = scale_nm
        self._max_age_s = max_age_s
        self._clock = clock
        self._lock = threading.Lock()
        self._value = math.nan
        self._at_s = -math.inf
        self.node_id = node_id
        self._node: Any = cast(Any, canopen.RemoteNode(node_id, sensor_dictionary(node_id)))
        network.add_node(self._node)

    def open(self) -> None:
        """Check the device type by SDO, then listen to TPDO1 as the dictionary maps it."""
        try:
            device_type = int(self._node.sdo[0x1000].raw)
        except SdoCommunicationError as exc:
            raise DriveTimeout(f"torque sensor node {self.node_id}: no SDO answer ({exc})") from exc
        except SdoAbortedError as exc:
            raise DriveConfigurationMismatch(f"torque sensor node {self.node_id}: {exc}") from exc
        if device_type & 0xFFFF != DEVICE_TYPE_CIA404 & 0xFFFF:
            raise DriveConfigurationMismatch(
                f"torque sensor node {self.node_id}: device type 0x{device_type:08X} is not CiA 404"
            )
        self._node.tpdo.read(from_od=True)
        self._node.tpdo[1].add_callback(self._on_tpdo)
        self._node.nmt.state = "OPERATIONAL"

    def _on_tpdo(self, pdo: Any) -> None:
        value = float(pdo.map[0].raw)
        with self._lock:
            self._value, self._at_s = value * self._scale, self._clock()

    def torque_nm(self) -> float:
        """The newest reading, or NaN when none arrived within `max_age_s` (never blocks)."""
        with self._lock:
            fresh = self._clock() - self._at_s <= self._max_age_s
            return self._value if fresh else math.nan
