"""Per-call cost of the device side of the tick (`python -m bench.bench_loop --calls`): each
EposMaster call beside the same job through canopen's per-variable API."""

from __future__ import annotations

import logging
import math
import os
import tempfile
import threading
import time
from array import array
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from bench.loop_stack import simulated_epos
from controller.app import connect_and_boot
from controller.device.cia402 import DriveState
from controller.device.epos_master import EposMaster
from controller.loop import RealtimeOptions
from controller.loop.realtime import RealtimeSession
from controller.settings import CanSettings, load

Figure = dict[str, Any]


def _call_cost_us(call: Callable[[], object], calls: int, pace_s: float = 0.001) -> tuple[float, float]:
    """p50 and p99 of one call, µs, each call paced like a tick (so the bus is never flooded)."""
    samples = array("d", bytes(8 * calls))
    for i in range(calls):
        t = time.perf_counter()
        call()
        samples[i] = time.perf_counter() - t
        time.sleep(max(0.0, pace_s - (time.perf_counter() - t)))
    arr = np.frombuffer(samples, dtype=np.float64) * 1e6
    return float(np.percentile(arr, 50)), float(np.percentile(arr, 99))


def controller_threads_of(master: EposMaster) -> list[threading.Thread]:
    """The master's receive threads (no link in the per-call measurement)."""
    from controller.loop import notifier_threads

    return notifier_threads(master.network.notifier)


def device_call_costs(calls: int = 3000) -> list[Figure]:
    """Per-call cost of the device side of the tick, against `genu sim` over python-can-remote.

    Run as the loop runs (SCHED_FIFO where permitted, CAN receive thread raised, GC managed), each
    EposMaster call beside what the same job costs through canopen's per-variable PdoVariable API
    (`pdo[index].raw = value` for each mapped object, then `transmit()`, and `sync.transmit()`;
    `pdo[index].raw` to decode), and one bare frame sent through the bus (python-can-remote's
    framing plus the loopback socket: what one frame sent on its own costs).
    """
    import can

    from controller.device.drive_configuration import DriveConfiguration
    from controller.device.drive_io import DriveCommand
    from controller.device.pdo_layout import pdo_layout

    logging.getLogger("canopen").setLevel(logging.WARNING)
    figures: list[Figure] = []
    with (
        tempfile.TemporaryDirectory(prefix="genu-bench-calls-") as tmp,
        simulated_epos(Path(tmp) / "sim.log") as channel,
    ):
        can_settings = load(CanSettings, interface="remote", channel=channel)
        master = EposMaster(can_settings, DriveConfiguration(loop_period_s=0.001))
        connect_and_boot(master, 30, 0.5)
        session = RealtimeSession(RealtimeOptions.for_controller(), controller_threads_of(master))
        session.enter()
        try:
            rpdo, tpdo1 = master.node.rpdo[1], master.node.tpdo[1]
            tpdo1_layout = pdo_layout(tpdo1)
            command = DriveCommand(int(master.controlword), 0)
            frame = can.Message(arbitration_id=0x77F, data=b"\x05", is_extended_id=False)
            bus = master.network.bus

            def rpdo_per_variable() -> None:
                rpdo[0x6040].raw = command.controlword
                rpdo[0x206B].raw = command.target_velocity_rpm
                rpdo.transmit()

            master.sync()
            master.wait_feedback(0.05)

            def rpdo_and_sync_through_canopen() -> None:
                rpdo_per_variable()
                master.network.sync.transmit()

            def rpdo_and_sync() -> None:
                master.write_command(command)
                master.sync()

            pairs: list[tuple[str, Callable[[], object], str, Callable[[], object] | None]] = [
                ("write_command + sync (RPDO1 and SYNC in one burst, heartbeat every 10 ms)", rpdo_and_sync,
                 "canopen per-variable encode, RPDO1 transmit, SYNC transmit", rpdo_and_sync_through_canopen),
                ("write_command (queues RPDO1)", lambda: master.write_command(command), "none", None),
                ("TPDO1 decode", lambda: tpdo1_layout.unpack_from(tpdo1.data),
                 "canopen per-variable decode",
                 lambda: (tpdo1[0x6041].raw, tpdo1[0x6064].raw, tpdo1[0x6078].raw)),
                ("sync (SYNC, heartbeat every 10 ms)", master.sync,
                 "one bare frame through the bus", lambda: bus.send(frame)),
                ("read_feedback", master.read_feedback, "none", None),
                ("step (CiA 402)", lambda: master.step(DriveState.SWITCHED_ON), "none", None),
            ]  # fmt: skip
            for name, ours, anchor, theirs in pairs:
                p50, p99 = _call_cost_us(ours, calls)
                a50, a99 = _call_cost_us(theirs, calls) if theirs is not None else (math.nan, math.nan)
                condition = (
                    f"{calls} calls paced at 1 ms, EposMaster over python-can-remote to genu sim, "
                    f"RealtimeOptions.for_controller(); load avg {os.getloadavg()[0]:.1f} "
                    f"on {os.cpu_count()} cores"
                )
                for q, value, anchor_value in (("p50", p50, a50), ("p99", p99, a99)):
                    figures.append({
                        "bench": "loop", "figure": f"{name} {q}", "value": value, "unit": "us",
                        "condition": condition, "anchor": anchor, "anchor_value": anchor_value,
                    })  # fmt: skip
        finally:
            session.exit()
            master.close()
    return figures
