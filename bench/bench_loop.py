"""Loop timing of the real controller tick: Genu's deadline loop beside opensourceleg's SoftRealtimeLoop.

The tick runs as `genu controller` builds it, against `genu sim` over python-can-remote, in turns of
5 s under each loop. What each figure measures and how: docs/bench-loop.md. SoftRealtimeLoop
installs signal handlers, so `run` must be called from the main thread.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import signal
import tempfile
import threading
import time
from array import array
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from bench.loop_stack import _Console, _Controller, controller, simulated_epos
from controller import compiled
from controller.app import (
    controller_threads,
)
from controller.device.cia402 import DriveState
from controller.loop import (
    DEFAULT_SPIN_MARGIN_S,
    DeadlineLoop,
    MonotonicClock,
    RealtimeOptions,
)
from controller.loop.deadline import TickStart
from controller.loop.realtime import RealtimeSession

Figure = dict[str, Any]
ANCHOR = "opensourceleg SoftRealtimeLoop"
SWEEP_MARGINS_S = (0.0, 100e-6, 300e-6, 1000e-6)
TURN_S = 5.0

log = logging.getLogger("genu.bench.loop")


class _Recorder:
    """Start and compute time (wall and the loop thread's CPU), its bus I/O and after-SYNC parts,
    feedback freshness and torque-loop state of every tick (preallocated)."""

    def __init__(self, ctl: _Controller, capacity: int, origin_s: float) -> None:
        self.runtime = ctl.runtime
        self.tick = ctl.runtime.tick
        self.master = ctl.master
        self.chain = ctl.runtime.chain
        self.origin_s = origin_s
        self.starts = array("d", bytes(8 * capacity))
        self.computes = array("d", bytes(8 * capacity))
        self.cpu = array("d", bytes(8 * capacity))
        self.bus_io = array("d", bytes(8 * capacity))
        self.after_sync = array("d", bytes(8 * capacity))
        self.fresh = array("b", bytes(capacity))
        self.enabled = array("b", bytes(capacity))
        self.n = 0
        self.capacity = capacity
        self.chunk_starts: list[int] = []
        self.cpu_s = 0.0
        self.wall_s = 0.0
        #: CPU seconds of the controller's other threads during the turns, by thread name.
        self.thread_cpu_s: dict[str, float] = {}

    def __call__(self, start: TickStart) -> bool:
        cpu0 = time.thread_time()  # outside the wall-clock window: it costs about 0.5 us itself
        t = time.perf_counter()
        # One controller clock across all turns: each loop run starts its own at 0.
        self.tick(TickStart(start.index, t - self.origin_s, start.deadline_s, start.lateness_s,
                            start.period_s, start.previous))  # fmt: skip
        end = time.perf_counter()
        cpu1 = time.thread_time()
        if self.n < self.capacity:
            self.starts[self.n] = t
            self.computes[self.n] = end - t
            self.cpu[self.n] = cpu1 - cpu0
            self.bus_io[self.n] = self.runtime.last_bus_io_s
            self.after_sync[self.n] = self.runtime.last_after_sync_s
            self.fresh[self.n] = self.master.last_fresh
            self.enabled[self.n] = self.chain.enabled
            self.n += 1
        return self.n < self.capacity


Runner = Callable[[_Recorder, float], None]


def _deadline_runner(
    rate_hz: float, ctl: _Controller, realtime: RealtimeOptions, clock: MonotonicClock
) -> Runner:
    def run_loop(recorder: _Recorder, seconds: float) -> None:
        loop = DeadlineLoop(
            rate_hz, clock=clock, realtime=realtime, companions=controller_threads()
        )
        loop.run(recorder, duration_s=seconds)

    return run_loop


def _soft_realtime_runner(rate_hz: float) -> Runner:
    from opensourceleg.utilities.softrealtimeloop import SoftRealtimeLoop

    period = 1.0 / rate_hz

    def run_loop(recorder: _Recorder, seconds: float) -> None:
        saved = {sig: signal.getsignal(sig) for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)}
        try:
            loop = SoftRealtimeLoop(dt=period, report=False)
            t0 = time.perf_counter()
            end = t0 + seconds
            for k, _ in enumerate(loop):
                now = time.perf_counter()
                # SoftRealtimeLoop tells the tick nothing of its timing: the nominal grid stands in.
                if not recorder(TickStart(k, now - t0, t0 + k * period, 0.0, period, None)) or now >= end:
                    loop.stop()
        finally:
            for sig, handler in saved.items():  # it replaces the process's signal handlers
                signal.signal(sig, handler)

    return run_loop


#: The controller's threads besides the loop whose CPU time is reported per tick.
COMPANIONS = ("genu-link",)


def _thread_cpu_s() -> dict[str, float]:
    """CPU time of each companion thread so far (its POSIX thread CPU clock)."""
    out: dict[str, float] = {}
    for thread in threading.enumerate():
        if thread.name in COMPANIONS and thread.ident is not None:
            with contextlib.suppress(OSError):  # ended meanwhile
                out[thread.name] = time.clock_gettime(time.pthread_getcpuclockid(thread.ident))
    return out


def _run_turn(runner: Runner, recorder: _Recorder, seconds: float) -> None:
    recorder.chunk_starts.append(recorder.n)
    threads0 = _thread_cpu_s()
    cpu0, wall0 = time.process_time(), time.perf_counter()
    runner(recorder, seconds)
    recorder.cpu_s += time.process_time() - cpu0
    recorder.wall_s += time.perf_counter() - wall0
    for name, cpu in _thread_cpu_s().items():
        if name in threads0:
            recorder.thread_cpu_s[name] = recorder.thread_cpu_s.get(name, 0.0) + cpu - threads0[name]


def _figures(recorder: _Recorder, seconds: float, rate_hz: float) -> dict[str, float]:
    n = recorder.n
    period = 1.0 / rate_hz
    starts = np.frombuffer(recorder.starts, dtype=np.float64, count=n)
    computes = np.frombuffer(recorder.computes, dtype=np.float64, count=n)
    periods = np.diff(starts)
    within = np.ones(periods.size, dtype=bool)
    for first in recorder.chunk_starts[1:]:  # the step between turns is not a period of either loop
        if 0 < first <= periods.size:
            within[first - 1] = False
    periods = periods[within]
    error = np.abs(periods - period) if periods.size else np.zeros(1)
    fresh = np.frombuffer(recorder.fresh, dtype=np.int8, count=n)
    enabled = np.frombuffer(recorder.enabled, dtype=np.int8, count=n)
    cpu = np.frombuffer(recorder.cpu, dtype=np.float64, count=n)
    bus_io = np.frombuffer(recorder.bus_io, dtype=np.float64, count=n)
    after_sync = np.frombuffer(recorder.after_sync, dtype=np.float64, count=n)

    def p(values: np.ndarray[Any, Any], q: float) -> float:
        return float(np.percentile(values, q) * 1e6) if n else 0.0

    return {
        "ticks": float(n),
        "period_error_p50_us": float(np.percentile(error, 50) * 1e6),
        "period_error_p99_us": float(np.percentile(error, 99) * 1e6),
        "period_error_max_us": float(error.max() * 1e6),
        "compute_p99_us": float(np.percentile(computes, 99) * 1e6) if n else 0.0,
        "compute_p50_us": float(np.percentile(computes, 50) * 1e6) if n else 0.0,
        # The same compute time in parts (per tick, then the percentile): the loop thread's CPU time
        # (wall minus CPU: waits for the GIL or a core), the bus I/O (drive.sync(): the tick's
        # frames written), the rest (tick work), and start to SYNC sent (what delays the drive).
        "compute_cpu_p50_us": p(cpu, 50),
        "compute_cpu_p99_us": p(cpu, 99),
        "bus_io_p50_us": p(bus_io, 50),
        "bus_io_p99_us": p(bus_io, 99),
        "tick_work_p50_us": p(computes - bus_io, 50),
        "tick_work_p99_us": p(computes - bus_io, 99),
        "start_to_sync_p99_us": p(computes - after_sync, 99),
        **{
            f"{name.removeprefix('genu-').replace('-', '_')}_thread_cpu_per_tick_us": (
                recorder.thread_cpu_s.get(name, 0.0) / n * 1e6 if n else 0.0
            )
            for name in COMPANIONS
        },
        "overruns": float(int(np.count_nonzero(periods > 1.5 * period))),
        "tpdo_fresh_percent": float(100.0 * fresh.mean()) if n else 0.0,
        "torque_loop_running_percent": float(100.0 * enabled.mean()) if n else 0.0,
        "missed_ticks_percent": max(0.0, 100.0 * (1.0 - n / (seconds * rate_hz))),
        "cpu_load_percent": recorder.cpu_s / recorder.wall_s * 100.0 if recorder.wall_s > 0 else 0.0,
    }


def _measure_interleaved(
    runners: dict[str, Runner], ctl: _Controller, seconds: float, rate_hz: float, origin_s: float,
    turn_s: float = TURN_S,
) -> dict[str, dict[str, float]]:
    """Every variant for `seconds`, in turns of `turn_s`, back to back so the drive stays enabled."""
    turn = min(turn_s, seconds)
    rounds = max(1, math.ceil(seconds / turn - 1e-9))
    capacity = int(rounds * turn * rate_hz * 1.5) + 10
    recorders = {name: _Recorder(ctl, capacity, origin_s) for name in runners}
    for _ in range(rounds):
        for name, runner in runners.items():
            _run_turn(runner, recorders[name], turn)
    return {name: _figures(rec, rounds * turn, rate_hz) for name, rec in recorders.items()}


def _fifo_permitted() -> bool:
    session = RealtimeSession(RealtimeOptions(fifo_priority=1, manage_gc=False))
    session.enter()
    permitted = session.fifo_applied
    session.exit()
    return permitted


def _enable(ctl: _Controller, rate_hz: float, origin_s: float, timeout_s: float = 5.0) -> bool:
    """Tick under the deadline loop until the console's ENABLE has the drive in OPERATION_ENABLED.

    False if it did not within `timeout_s` (a starved simulator misses its heartbeat, and the
    supervisor stops): the benchmark then measures what the tick does, and reports the enabled share.
    """
    ticks_per_check = max(1, int(0.1 * rate_hz))
    deadline = time.monotonic() + timeout_s
    recorder = _Recorder(ctl, ticks_per_check, origin_s)
    companions = controller_threads()
    loop = DeadlineLoop(rate_hz, realtime=RealtimeOptions.for_controller(), companions=companions)
    while not (ctl.master.state is DriveState.OPERATION_ENABLED and ctl.runtime.status()["enabled"]):
        if time.monotonic() > deadline:
            log.warning("the drive did not enable within %.1f s: %s", timeout_s, ctl.runtime.status())
            return False
        recorder.n = 0
        loop.run(recorder, max_ticks=ticks_per_check)
    for _ in range(5):  # let the ramp-up settle before the measured turns
        recorder.n = 0
        loop.run(recorder, max_ticks=ticks_per_check)
    return True


def run(seconds: float, rate_hz: float, *, sweep: bool = False) -> list[Figure]:
    """Figures for both loops running the controller tick at `rate_hz` for `seconds` each."""
    if threading.current_thread() is not threading.main_thread():
        raise RuntimeError("bench_loop.run must be called from the main thread (SoftRealtimeLoop signals)")
    logging.getLogger("canopen").setLevel(logging.WARNING)
    with tempfile.TemporaryDirectory(prefix="genu-bench-loop-") as tmp:
        tmp_path = Path(tmp)
        startup0 = time.perf_counter()
        with simulated_epos(tmp_path / "sim.log") as channel, controller(channel, rate_hz, tmp_path) as ctl:
            console = _Console(ctl.settings, tmp_path / "console.log")
            try:
                origin = time.perf_counter()
                enabled_at_start = _enable(ctl, rate_hz, origin)
                startup_s = time.perf_counter() - startup0
                fifo = _fifo_permitted()
                runners: dict[str, Runner] = {
                    "ours": _deadline_runner(
                        rate_hz, ctl, RealtimeOptions.for_controller(), MonotonicClock()
                    ),
                    "theirs": _soft_realtime_runner(rate_hz),
                }
                results = _measure_interleaved(runners, ctl, seconds, rate_hz, origin)
                swept: list[tuple[str, dict[str, float]]] = []
                sweep_s = min(5.0, seconds / 10.0)
                if sweep:
                    variants = {
                        f"margin {m * 1e6:.0f} us": _deadline_runner(
                            rate_hz, ctl, RealtimeOptions.for_controller(), MonotonicClock(spin_margin_s=m)
                        )
                        for m in SWEEP_MARGINS_S
                    }
                    swept = list(
                        _measure_interleaved(variants, ctl, sweep_s, rate_hz, origin, turn_s=1.0).items()
                    )
            finally:
                enables = console.stop()
    return _as_figures(results, swept, seconds, rate_hz, fifo, startup_s, enables, sweep_s, enabled_at_start)


def _as_figures(
    results: dict[str, dict[str, float]], swept: list[tuple[str, dict[str, float]]], seconds: float,
    rate_hz: float, fifo: bool, startup_s: float, enables: int, sweep_s: float, enabled_at_start: bool,
) -> list[Figure]:
    ours, theirs = results["ours"], results["theirs"]
    priority = "SCHED_FIFO 80 loop + 75 CAN receive threads" if fifo else "normal priority (no SCHED_FIFO)"
    load1 = os.getloadavg()[0]
    base = (
        f"{rate_hz:g} Hz, real controller tick over python-can-remote to genu sim (held leg, transparent, "
        f"H-infinity), {seconds:g} s in turns of {min(TURN_S, seconds):g} s, ours for_controller() "
        f"({priority}), margin {DEFAULT_SPIN_MARGIN_S * 1e6:.0f} us; theirs normal priority; "
        f"load avg {load1:.1f} on {os.cpu_count()} cores; hot path {compiled.description()} (GENU_COMPILED)"
    )
    units = {
        "ticks": "ticks", "overruns": "ticks", "cpu_load_percent": "%", "missed_ticks_percent": "%",
        "tpdo_fresh_percent": "%", "torque_loop_running_percent": "%",
    }  # fmt: skip
    figures: list[Figure] = [
        {"bench": "loop", "figure": name, "value": value, "unit": units.get(name, "us"), "condition": base,
         "anchor": ANCHOR, "anchor_value": theirs[name]}
        for name, value in ours.items()
    ]  # fmt: skip
    figures.append({
        "bench": "loop", "figure": "startup_s", "value": startup_s, "unit": "s",
        "condition": f"{rate_hz:g} Hz, genu sim start, boot (SDO configuration), enable "
        f"({'enabled' if enabled_at_start else 'NOT enabled within 5 s'}); "
        f"{enables} ENABLE commands from the console in all", "anchor": "none", "anchor_value": math.nan,
    })  # fmt: skip
    if swept:
        reference = swept[0][1]
        for label, result in swept:
            for name in ("period_error_p99_us", "compute_p99_us", "tpdo_fresh_percent", "cpu_load_percent"):
                figures.append({
                    "bench": "loop", "figure": f"sweep_{name}", "value": result[name],
                    "unit": units.get(name, "us"),
                    "condition": f"{rate_hz:g} Hz, real tick, {label}, {sweep_s:g} s in turns of "
                    f"{min(1.0, sweep_s):g} s",
                    "anchor": "pure sleep (margin 0 us)", "anchor_value": reference[name],
                })  # fmt: skip
    return figures


def profile_tick(seconds: float, rate_hz: float, top: int = 25) -> str:
    """cProfile of `runtime.tick` under the deadline loop, drive enabled as in `run`: where the time goes."""
    import cProfile
    import io
    import pstats

    logging.getLogger("canopen").setLevel(logging.WARNING)
    with tempfile.TemporaryDirectory(prefix="genu-bench-loop-") as tmp:
        tmp_path = Path(tmp)
        with simulated_epos(tmp_path / "sim.log") as channel, controller(channel, rate_hz, tmp_path) as ctl:
            console = _Console(ctl.settings, tmp_path / "console.log")
            try:
                origin = time.perf_counter()
                _enable(ctl, rate_hz, origin)
                recorder = _Recorder(ctl, int(seconds * rate_hz) + 10, origin)
                profiler = cProfile.Profile()

                def tick(start: TickStart) -> bool:
                    profiler.enable()
                    try:
                        return recorder(start)
                    finally:
                        profiler.disable()

                DeadlineLoop(rate_hz, realtime=RealtimeOptions.for_controller()).run(tick, duration_s=seconds)
            finally:
                console.stop()
    out = io.StringIO()
    stats = pstats.Stats(profiler, stream=out)
    stats.sort_stats("tottime").print_stats(top)
    stats.sort_stats("cumulative").print_stats(top)
    ticks = recorder.n
    return f"{ticks} ticks profiled at {rate_hz:g} Hz\n{out.getvalue()}"


if __name__ == "__main__":
    import argparse

    from bench.cli import format_table

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--sweep", action="store_true", help="also sweep the deadline loop's wake-up margin")
    parser.add_argument("--profile", action="store_true", help="cProfile the tick instead of comparing loops")
    parser.add_argument("--calls", action="store_true", help="per-call cost of the device side of the tick")
    args = parser.parse_args()
    if args.calls:
        from bench.device_calls import device_call_costs

        print(format_table(device_call_costs()))
        raise SystemExit(0)
    if args.profile:
        print(profile_tick(args.seconds, args.rate))
        raise SystemExit(0)
    print(format_table(run(args.seconds, args.rate, sweep=args.sweep)))
