"""Fast polling of a running `genu sim`'s status over its control endpoint (for reaction timing).

`SimControlClient` opens one socket per call, which is right for trainee actions; timing the drive
from the outside wants a reply every millisecond or so, so this keeps one REQ socket open. The
request and reply are the control endpoint's own (controller/device/sim_process.py).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import msgpack
import zmq

from controller.link.keys import load_keys


@dataclass(frozen=True)
class SimReading:
    #: the simulator's time.time() when it read the state (SimStatus.unix_time_s): the drive's own
    #: time, which a loaded machine does not delay as it delays this process's receipt of the reply
    t_s: float
    power_stage_on: bool
    current_a: float
    drive_state: str
    error_name: str
    #: how long the power stage had been off when the simulator read the state (NaN while on)
    power_stage_off_for_s: float

    @property
    def power_off_t_s(self) -> float:
        """When the power stage switched off, on the simulator's time.time(): however late this
        process got to ask (a loaded machine deschedules it), the drive's own account of when."""
        return self.t_s - self.power_stage_off_for_s


class SimWatch:
    def __init__(self, endpoint: str, timeout_s: float = 1.0) -> None:
        self._ctx: Any = zmq.Context()
        self._sock: Any = self._ctx.socket(zmq.REQ)
        load_keys().connect(self._sock)
        self._sock.setsockopt(zmq.LINGER, 0)
        self._sock.setsockopt(zmq.RCVTIMEO, round(timeout_s * 1000))
        self._sock.connect(endpoint)

    def read(self) -> SimReading:
        self._sock.send(msgpack.packb({"op": "status"}))
        reply = msgpack.unpackb(self._sock.recv(), raw=False)
        status = reply["status"]
        return SimReading(
            float(status["unix_time_s"]),
            bool(status["power_stage_on"]),
            float(status["current_a"]),
            str(status["drive_state"]),
            str(status["error_name"]),
            float(status["power_stage_off_for_s"]),
        )

    def until(self, predicate: Any, timeout_s: float) -> tuple[SimReading, list[SimReading]]:
        """Poll until `predicate(reading)`; the first reading that satisfies it, and all readings."""
        readings: list[SimReading] = []
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            reading = self.read()
            readings.append(reading)
            if predicate(reading):
                return reading, readings
        raise AssertionError(f"simulator never satisfied the condition within {timeout_s} s: {readings[-1:]}")

    def close(self) -> None:
        self._sock.close(linger=0)
        self._ctx.term()
