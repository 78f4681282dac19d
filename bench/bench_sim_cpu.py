"""CPU per second of the `genu sim` process while a master runs the controller's bus cycle.

The master (EposMaster, in this process) does per tick what the control loop does: the read of the
TPDO set answering the previous SYNC, `write_command()` (RPDO1), `sync()` (heartbeat when due,
SYNC), on a deadline grid at `rate_hz` (the rate it achieved is printed: a loaded machine slows
this process), with the drive enabled and turning. The simulator's CPU time (user plus
system, /proc) over the window is divided by the wall time: on a 2-core machine 2000 ms/s is all
there is. Its idle figure (no master connected, the drive thread and timers only) is printed beside.
CPU time hardly depends on the machine's load, unlike latencies.

Targets (issue 17): at most 100 ms/s at 200 Hz and 400 ms/s at 1 kHz.
"""

from __future__ import annotations

import os
import sys
import time
import uuid
from typing import Any

from controller import compiled
from controller.app import controller_threads
from controller.device.cia402 import DriveState
from controller.device.drive_io import DriveCommand
from controller.device.epos_master import EposMaster
from controller.loop.realtime import RealtimeOptions, RealtimeSession
from controller.processes import start_sim, stop_sim
from controller.settings import CanSettings

Figure = dict[str, Any]

TARGET_MS_PER_S = {200.0: 100.0, 1000.0: 400.0}
_CLOCK_TICKS_PER_S = os.sysconf("SC_CLK_TCK")


def process_cpu_s(pid: int) -> float:
    """User plus system CPU time of a process so far, s."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / _CLOCK_TICKS_PER_S


def _cpu_ms_per_s(pid: int, window: Any) -> float:
    c0, t0 = process_cpu_s(pid), time.monotonic()
    window()
    return 1000.0 * (process_cpu_s(pid) - c0) / (time.monotonic() - t0)


def run(seconds: float = 10.0, rate_hz: float = 200.0) -> list[Figure]:
    sim = start_sim(args=("--channel", f"genu-bench-cpu-{uuid.uuid4().hex}"))
    master = EposMaster(CanSettings(interface="remote", channel=sim.channel))
    period_s = 1.0 / rate_hz
    ticks = stale = 0
    achieved_hz = float("nan")

    def cycle() -> None:
        nonlocal ticks, stale
        end = time.monotonic() + seconds
        next_tick = time.monotonic()
        while time.monotonic() < end:
            # As the runtime's tick: the set answering the previous SYNC, the command, then SYNC.
            stale += not master.read_feedback().fresh
            master.step(DriveState.OPERATION_ENABLED)
            master.write_command(DriveCommand(master.controlword, 300))
            master.sync()
            ticks += 1
            next_tick += period_s
            time.sleep(max(0.0, next_tick - time.monotonic()))

    # The simulator imports as this process does (same GENU_COMPILED, same build).
    sim_path = "compiled" if compiled.active() else "pure Python"
    try:
        idle = _cpu_ms_per_s(sim.proc.pid, lambda: time.sleep(min(3.0, seconds)))
        master.open()
        master.boot()
        master.drive_to(DriveState.OPERATION_ENABLED)
        # The master's threads real-time as the controller's (where permitted), so that a loaded
        # machine slows the rate asked for less; the simulator runs its own SCHED_FIFO.
        session = RealtimeSession(RealtimeOptions.for_controller(), controller_threads())
        session.enter()
        try:
            started = time.monotonic()
            busy = _cpu_ms_per_s(sim.proc.pid, cycle)
            achieved_hz = ticks / (time.monotonic() - started)
        finally:
            session.exit()
    finally:
        master.close()
        stop_sim(sim)
    condition = (
        f"genu sim (orthosis physics) with an EposMaster over python-can-remote on loopback at "
        f"{rate_hz:.0f} Hz ({achieved_hz:.0f} Hz achieved), {ticks} ticks ({stale} without the set "
        "answering the previous SYNC); "
        f"load average {os.getloadavg()[0]:.1f}; simulator's hot path {sim_path}"
    )
    return [
        {
            "bench": "sim",
            "figure": f"genu sim CPU per second at {rate_hz:.0f} Hz",
            "value": busy,
            "unit": "ms/s",
            "condition": condition,
            "anchor": "issue 17 target <=",
            "anchor_value": TARGET_MS_PER_S.get(rate_hz, float("nan")),
        },
        {
            "bench": "sim",
            "figure": "genu sim CPU per second, idle",
            "value": idle,
            "unit": "ms/s",
            "condition": "no master connected: the drive thread and its timers",
            "anchor": "none",
            "anchor_value": float("nan"),
        },
    ]


if __name__ == "__main__":
    from bench.cli import format_table

    rate = float(sys.argv[2]) if len(sys.argv) > 2 else 200.0
    print(format_table(run(float(sys.argv[1]) if len(sys.argv) > 1 else 10.0, rate)))
