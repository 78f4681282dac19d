"""A passive CAN monitor for integration tests: a second python-can-remote client on the simulator's bus.

It sees every frame the controller and the simulated EPOS exchange and decodes the PDOs with
canopen's PDO maps, laid out exactly as the EPOS master maps them (controller/device/epos_master.py
TPDO1_OBJECTS, TPDO2_OBJECTS, RPDO1_OBJECTS), never by hand. It only listens: nothing is sent.

Timestamps are those python-can's virtual bus stamps (wall clock, time.time()) when a frame was put
on the channel inside the simulator process, so they are comparable with each other, with the
controller's telemetry `unix_time_s` and with time.time() in the test.
"""

from __future__ import annotations

import itertools
import threading
from dataclasses import dataclass
from typing import Any

import canopen

from controller.device import epos_objects as obj
from controller.device.epos_master import RPDO1_OBJECTS, TPDO1_OBJECTS, TPDO2_OBJECTS

SYNC_COB_ID = 0x80
CONTROLLER_HEARTBEAT_COB_ID = 0x700 + 127


@dataclass(frozen=True)
class Tpdo1:
    t_s: float
    statusword: int
    motor_position_counts: int
    current_ma: int


@dataclass(frozen=True)
class Tpdo2:
    t_s: float
    motor_velocity_rpm: int
    output_position_counts: int


@dataclass(frozen=True)
class Rpdo1:
    t_s: float
    controlword: int
    target_velocity_rpm: int


@dataclass(frozen=True)
class Emcy:
    t_s: float
    code: int


class CanMonitor:
    """Listen on ws://127.0.0.1:PORT/ (the `genu sim` server) and record decoded frames."""

    def __init__(self, channel: str, node_id: int = 1) -> None:
        self._lock = threading.Lock()
        self.tpdo1: list[Tpdo1] = []
        self.tpdo2: list[Tpdo2] = []
        self.rpdo1: list[Rpdo1] = []
        self.sync_t_s: list[float] = []
        self.controller_heartbeat_t_s: list[float] = []
        self.emcy: list[Emcy] = []
        self.network: Any = canopen.Network()
        self.network.NOTIFIER_CYCLE = 0.1
        self.network.connect(interface="remote", channel=channel)
        self.node: Any = canopen.RemoteNode(node_id, str(obj.eds_path()))
        self.network.add_node(self.node)
        for pdo_set, number, objects, callback in (
            (self.node.tpdo, 1, TPDO1_OBJECTS, self._on_tpdo1),
            (self.node.tpdo, 2, TPDO2_OBJECTS, self._on_tpdo2),
            (self.node.rpdo, 1, RPDO1_OBJECTS, self._on_rpdo1),
        ):
            pdo = pdo_set[number]
            pdo.read(from_od=True)  # COB-IDs of the predefined connection set, from the EDS
            pdo.clear()
            for index, subindex in objects:
                pdo.add_variable(index, subindex)
            pdo.enabled = True
            pdo.add_callback(callback)
            pdo.subscribe()
        self.network.subscribe(SYNC_COB_ID, self._on_sync)
        self.network.subscribe(CONTROLLER_HEARTBEAT_COB_ID, self._on_controller_heartbeat)
        self.network.subscribe(0x80 + node_id, self._on_emcy)

    def close(self) -> None:
        self.network.disconnect()

    def __enter__(self) -> CanMonitor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def clear(self) -> None:
        with self._lock:
            for log in (self.tpdo1, self.tpdo2, self.rpdo1, self.sync_t_s, self.controller_heartbeat_t_s,
                        self.emcy):  # fmt: skip
                log.clear()

    def snapshot(self) -> tuple[list[Tpdo1], list[Tpdo2], list[Rpdo1], list[float]]:
        with self._lock:
            return list(self.tpdo1), list(self.tpdo2), list(self.rpdo1), list(self.sync_t_s)

    def _on_tpdo1(self, pdo: Any) -> None:
        frame = Tpdo1(
            float(pdo.timestamp),
            int(pdo[obj.STATUSWORD[0]].raw),
            int(pdo[obj.POSITION_ACTUAL[0]].raw),
            int(pdo[obj.CURRENT_ACTUAL[0]].raw),
        )
        with self._lock:
            self.tpdo1.append(frame)

    def _on_tpdo2(self, pdo: Any) -> None:
        frame = Tpdo2(
            float(pdo.timestamp),
            int(pdo[obj.VELOCITY_ACTUAL[0]].raw),
            int(pdo[obj.OUTPUT_ENCODER_OBJECT[0]].raw),
        )
        with self._lock:
            self.tpdo2.append(frame)

    def _on_rpdo1(self, pdo: Any) -> None:
        frame = Rpdo1(
            float(pdo.timestamp), int(pdo[obj.CONTROLWORD[0]].raw), int(pdo[obj.VELOCITY_MODE_SETTING[0]].raw)
        )
        with self._lock:
            self.rpdo1.append(frame)

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._lock:
            self.sync_t_s.append(timestamp)

    def _on_controller_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._lock:
            self.controller_heartbeat_t_s.append(timestamp)

    def _on_emcy(self, can_id: int, data: bytearray, timestamp: float) -> None:
        code = int.from_bytes(bytes(data[:2]), "little") if len(data) >= 2 else -1
        with self._lock:
            self.emcy.append(Emcy(timestamp, code))


def percentile(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q / 100.0 * (len(ordered) - 1)))]


def gaps(times: list[float]) -> list[float]:
    return [b - a for a, b in itertools.pairwise(times)]
