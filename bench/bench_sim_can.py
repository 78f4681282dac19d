"""SYNC → TPDO → RPDO cycle of the EposMaster against `genu sim` in another process (python-can-remote).

One cycle, as the control loop does it each tick: `sync()` (controller heartbeat when due + SYNC),
wait until both TPDOs answering that SYNC are in, `write_command()` (RPDO1). The simulator runs the
simulated orthosis in real time; the master talks to it over a websocket on loopback.

Anchor, measured in the same run and interleaved tick by tick: a plain CAN frame round trip through
the same remote server between two remote clients of this process (A → server → B, B echoes,
B → server → A: two websocket legs, where the SYNC → TPDO path has one leg each way plus the
simulated drive). The machine may be shared: figures are noisy.
"""

from __future__ import annotations

import signal
import sys
import time
import uuid
from typing import Any

import can
import numpy as np

from controller.device.cia402 import DriveState
from controller.device.drive_configuration import DriveConfiguration
from controller.device.drive_io import DriveCommand
from controller.device.epos_master import EposMaster
from controller.processes import start_sim, stop_sim
from controller.settings import CanSettings

Figure = dict[str, Any]

BENCH = "sim"
TICK_S = 0.005
ANCHOR = "python-can-remote round trip measured in the same run"
_PING_ID = 0x7E0
_PONG_ID = 0x7E1


class _Echo(can.Listener):
    def __init__(self, bus: can.BusABC) -> None:
        self._bus = bus

    def on_message_received(self, msg: can.Message) -> None:
        if msg.arbitration_id == _PING_ID:
            self._bus.send(can.Message(arbitration_id=_PONG_ID, data=msg.data, is_extended_id=False))


def _round_trip(bus: can.BusABC, seq: int) -> float | None:
    """One ping through the server to the echo client and back; None when lost (over 4 ticks)."""
    payload = seq.to_bytes(4, "little")
    t0 = time.perf_counter()
    bus.send(can.Message(arbitration_id=_PING_ID, data=payload, is_extended_id=False))
    deadline = t0 + 4 * TICK_S
    while (left := deadline - time.perf_counter()) > 0:
        reply = bus.recv(left)
        if reply is not None and reply.arbitration_id == _PONG_ID and bytes(reply.data) == payload:
            return time.perf_counter() - t0
    return None


def _heartbeat_loss_stop_ms(master: EposMaster) -> float:
    """Stop the controller heartbeat, keep the loop going; ms from the last heartbeat to zero current."""
    for _ in range(20):  # one more second of ordinary ticks at 1500 rpm so the motor carries current
        master.sync()
        master.wait_feedback(TICK_S)
        master.step(DriveState.OPERATION_ENABLED)
        master.write_command(DriveCommand(master.controlword, 1500))
        time.sleep(TICK_S)
    master.stop_heartbeat()
    last_beat = master.last_heartbeat_sent_s
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:
        master.sync()
        feedback = master.wait_feedback(TICK_S)
        if feedback.fresh and feedback.current_ma == 0 and master.state is DriveState.FAULT:
            return (feedback.timestamp_s - last_beat) * 1e3
        master.write_command(DriveCommand(master.controlword, 1500))
        time.sleep(0.001)
    return float("nan")


def _percentiles_us(samples: list[float]) -> tuple[float, float]:
    if not samples:
        return float("nan"), float("nan")
    arr = np.asarray(samples) * 1e6
    return float(np.percentile(arr, 50)), float(np.percentile(arr, 99))


def run(seconds: float) -> list[Figure]:
    sim = start_sim(args=("--channel", f"genu-bench-{uuid.uuid4().hex}"))
    channel = sim.channel
    master = EposMaster(CanSettings(interface="remote", channel=channel))
    bus_a = can.Bus(interface="remote", channel=channel)
    bus_b = can.Bus(
        interface="remote", channel=channel, can_filters=[{"can_id": _PING_ID, "can_mask": 0x7FF}]
    )
    echo = can.Notifier(bus_b, [_Echo(bus_b)], timeout=0.1)
    bus_a.set_filters([{"can_id": _PONG_ID, "can_mask": 0x7FF}])
    cycles: list[float] = []
    trips: list[float] = []
    stale = 0
    ticks = 0
    stop_ms = float("nan")
    try:
        master.open()
        master.boot()
        master.drive_to(DriveState.OPERATION_ENABLED)
        end = time.monotonic() + seconds
        next_tick = time.monotonic()
        while time.monotonic() < end:
            t0 = time.perf_counter()
            master.sync()
            feedback = master.wait_feedback(TICK_S)
            master.step(DriveState.OPERATION_ENABLED)
            master.write_command(DriveCommand(master.controlword, 0))
            t1 = time.perf_counter()
            ticks += 1
            if feedback.fresh:
                cycles.append(t1 - t0)
            else:
                stale += 1
            trip = _round_trip(bus_a, ticks)
            if trip is not None:
                trips.append(trip)
            next_tick += TICK_S
            time.sleep(max(0.0, next_tick - time.monotonic()))
        stop_ms = _heartbeat_loss_stop_ms(master)
    finally:
        echo.stop()
        bus_a.shutdown()
        bus_b.shutdown()
        master.close()
        stop_sim(sim, signal.SIGTERM, timeout_s=5.0)
    c50, c99 = _percentiles_us(cycles)
    a50, a99 = _percentiles_us(trips)
    condition = (
        f"EposMaster ↔ genu sim (orthosis physics) over python-can-remote on loopback, 200 Hz, {ticks} cycles"
    )
    figures: list[Figure] = [
        {
            "bench": BENCH,
            "figure": "sync_cycle_p50_us",
            "value": c50,
            "unit": "us",
            "condition": condition,
            "anchor": ANCHOR + " (p50)",
            "anchor_value": a50,
        },
        {
            "bench": BENCH,
            "figure": "sync_cycle_p99_us",
            "value": c99,
            "unit": "us",
            "condition": condition,
            "anchor": ANCHOR + " (p99)",
            "anchor_value": a99,
        },
        {
            "bench": BENCH,
            "figure": "sync_cycle_stale_share",
            "value": stale / ticks if ticks else float("nan"),
            "unit": "1",
            "condition": condition + f"; TPDO set not in within {TICK_S * 1e3:.0f} ms",
            "anchor": ANCHOR + " (share lost, 20 ms)",
            "anchor_value": 1.0 - len(trips) / ticks if ticks else float("nan"),
        },
        {
            "bench": BENCH,
            "figure": "heartbeat_loss_to_zero_current_ms",
            "value": stop_ms,
            "unit": "ms",
            "condition": "controller heartbeat stopped (10 ms period) at 1500 rpm, SYNC continues; "
            "time to the first TPDO showing fault and 0 mA",
            "anchor": "consumer heartbeat time written to 0x1016 (design bound 150 ms)",
            "anchor_value": float(DriveConfiguration().consumer_heartbeat_ms),
        },
    ]
    return figures


if __name__ == "__main__":
    for fig in run(float(sys.argv[1]) if len(sys.argv) > 1 else 10.0):
        print(fig)
