"""A canopen Network whose frames can be dropped, delayed or silenced, for the simulated drive.

The faults act where a bad cable or an overloaded bus would: on the frames the simulated node sends
and receives. Delayed frames are released by `release_due`, which the node calls as simulated time
advances, so tests stay deterministic.
"""

from __future__ import annotations

import math
import random
import threading
from collections.abc import Callable
from dataclasses import dataclass

import can
import canopen


@dataclass(frozen=True, slots=True)
class LinkFaults:
    """What the link does to frames. Probabilities in [0, 1], delay in seconds."""

    drop_tx_probability: float = 0.0
    drop_rx_probability: float = 0.0
    tx_delay_s: float = 0.0
    silent: bool = False  # neither sends nor receives: a cut cable


class FaultyNetwork(canopen.Network):
    def __init__(self, bus: can.BusABC | None, clock: Callable[[], float], seed: int = 0) -> None:
        super().__init__(bus)
        self._clock = clock
        self._rng = random.Random(seed)
        self._lock = threading.Lock()
        self._delayed: list[tuple[float, int, bytes]] = []
        self.faults = LinkFaults()
        self.dropped_tx = 0
        self.dropped_rx = 0

    def send_message(self, can_id: int, data: bytes | bytearray | list[int], remote: bool = False) -> None:
        faults = self.faults
        if faults.silent:
            self.dropped_tx += 1
            return
        if faults.drop_tx_probability > 0.0 and self._rng.random() < faults.drop_tx_probability:
            self.dropped_tx += 1
            return
        if faults.tx_delay_s > 0.0:
            with self._lock:
                self._delayed.append((self._clock() + faults.tx_delay_s, can_id, bytes(data)))
            return
        super().send_message(can_id, bytes(data), remote)

    def next_due_s(self) -> float:
        """When the first delayed frame falls due on the injected clock (inf when none is queued)."""
        if not self._delayed:
            return math.inf
        with self._lock:
            return min((f[0] for f in self._delayed), default=math.inf)

    def release_due(self) -> None:
        """Send the delayed frames whose time has come, in the order they were queued."""
        if not self._delayed:  # nothing held back: no clock read, no lock (called every advance)
            return
        now = self._clock()
        with self._lock:
            due = [f for f in self._delayed if f[0] <= now]
            self._delayed = [f for f in self._delayed if f[0] > now]
        for _, can_id, data in due:
            super().send_message(can_id, data)

    def notify(self, can_id: int, data: bytearray, timestamp: float) -> None:
        faults = self.faults
        if faults.silent or (
            faults.drop_rx_probability > 0.0 and self._rng.random() < faults.drop_rx_probability
        ):
            self.dropped_rx += 1
            return
        super().notify(can_id, data, timestamp)
