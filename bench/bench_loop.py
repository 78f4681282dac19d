"""Loop timing: Genu's deadline loop beside opensourceleg's SoftRealtimeLoop, same tick work.

Both loops run the same tick for `seconds` at `rate_hz`; the tick is timed the same way for both
(perf_counter at its start and end), so the figures compare like with like:

- period error: |start_k − start_{k−1} − T|, p50 / p99 / max, µs
- missed ticks: share of the seconds·rate ticks that never ran (late loops lose ticks: the deadline
  loop skips grid points, SoftRealtimeLoop stretches its period)
- compute time p99, µs; overruns: periods longer than 1.5 T
- CAN receive latency p99: the tick sends a frame on a python-can virtual bus and a `can.Notifier`
  thread receives it; this shows whether the waiting strategy starves python-can's receive thread
- CPU load of the process, % of one core

The variants run in turns (5 s each, round after round) so that all of them see the same load of a
shared machine. Both loops are compared at normal priority; where SCHED_FIFO is permitted the
deadline loop runs once more with `RealtimeOptions.for_controller()`, the CAN receive thread raised
as its companion (same anchor, so the table shows what the priority adds).
A margin sweep then runs the deadline loop at normal priority with several wake-up margins (sleep
until margin before the deadline, then yield-spin), and with a pure busy spin, to choose
`DEFAULT_SPIN_MARGIN_S`.

The default tick work is a stand-in for the control tick (one CAN frame, a 6-state update, one
telemetry row packed); pass the real tick as `work`. The machine may be shared: figures are noisy.
SoftRealtimeLoop installs signal handlers, so `run` must be called from the main thread.
"""

from __future__ import annotations

import math
import signal
import threading
import time
import uuid
from array import array
from collections.abc import Callable, Sequence
from typing import Any

import can
import msgpack
import numpy as np

from controller.loop import (
    DEFAULT_SPIN_MARGIN_S,
    DeadlineLoop,
    MonotonicClock,
    RealtimeOptions,
    RealtimeSession,
    RunningHistogram,
    notifier_threads,
)

Figure = dict[str, Any]
ANCHOR = "opensourceleg SoftRealtimeLoop"
SWEEP_MARGINS_S = (0.0, 100e-6, 300e-6, 1000e-6)


class BusySpinClock(MonotonicClock):
    """Waits by spinning on the clock without yielding: the strategy the margin sweep argues against."""

    def sleep_until(self, deadline_s: float) -> None:
        now = time.perf_counter
        while now() < deadline_s:
            pass


class _CanProbe(can.Listener):
    """Frames sent from the tick, received by a python-can Notifier thread; latency per frame."""

    def __init__(self) -> None:
        channel = f"genu-bench-loop-{uuid.uuid4().hex[:8]}"
        self.tx = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self.rx = can.Bus(interface="virtual", channel=channel)
        self.latency = RunningHistogram(bin_s=1e-6, range_s=0.05)
        self.notifier = can.Notifier(self.rx, [self], timeout=0.1)

    def send(self) -> None:
        stamp = time.perf_counter_ns().to_bytes(8, "little")
        self.tx.send(can.Message(arbitration_id=0x80, data=stamp, is_extended_id=False))

    def on_message_received(self, msg: can.Message) -> None:
        sent = int.from_bytes(bytes(msg.data), "little")
        self.latency.add((time.perf_counter_ns() - sent) * 1e-9)

    def settle(self) -> None:
        time.sleep(0.05)  # let frames in flight land before the next run's histogram is swapped in

    def close(self) -> None:
        self.notifier.stop()
        self.tx.shutdown()
        self.rx.shutdown()


def default_work(probe: _CanProbe) -> Callable[[], None]:
    """A stand-in control tick: send one frame, step a 6-state linear system, pack a telemetry row."""
    a = [[0.9 if i == j else 0.01 * (i - j) for j in range(6)] for i in range(6)]
    x = [0.0] * 6
    packer = msgpack.Packer()

    def work() -> None:
        probe.send()
        nonlocal x
        x = [sum(a[i][j] * x[j] for j in range(6)) + 0.001 for i in range(6)]
        packer.pack([1, 0.1, 1.7e9, "operation_enabled", "transparent", "hinf", "", 0.0, *x, *x, *x, 0, ""])

    return work


class _Recorder:
    """Start and compute time of every tick, in preallocated arrays, over several chunks of running."""

    def __init__(self, work: Callable[[], object], capacity: int) -> None:
        self.work = work
        self.starts = array("d", bytes(8 * capacity))
        self.computes = array("d", bytes(8 * capacity))
        self.n = 0
        self.capacity = capacity
        self.chunk_starts: list[int] = []  # index of the first tick of each chunk
        self.cpu_s = 0.0
        self.wall_s = 0.0
        self.latency = RunningHistogram(bin_s=1e-6, range_s=0.05)

    def __call__(self) -> bool:
        t = time.perf_counter()
        self.work()
        if self.n < self.capacity:
            self.starts[self.n] = t
            self.computes[self.n] = time.perf_counter() - t
            self.n += 1
        return self.n < self.capacity


Runner = Callable[[_Recorder, float], None]


def _run_chunk(runner: Runner, recorder: _Recorder, seconds: float, probe: _CanProbe) -> None:
    probe.settle()
    probe.latency = recorder.latency
    recorder.chunk_starts.append(recorder.n)
    cpu0, wall0 = time.process_time(), time.perf_counter()
    runner(recorder, seconds)
    recorder.cpu_s += time.process_time() - cpu0
    recorder.wall_s += time.perf_counter() - wall0


def _figures(recorder: _Recorder, seconds: float, rate_hz: float) -> dict[str, float]:
    n = recorder.n
    period = 1.0 / rate_hz
    starts = np.frombuffer(recorder.starts, dtype=np.float64, count=n)
    computes = np.frombuffer(recorder.computes, dtype=np.float64, count=n)
    periods = np.diff(starts)
    # the step from one chunk to the next is not a period of either loop
    within = np.ones(periods.size, dtype=bool)
    for first in recorder.chunk_starts[1:]:
        if 0 < first <= periods.size:
            within[first - 1] = False
    periods = periods[within]
    error = np.abs(periods - period) if periods.size else np.zeros(1)
    latency = recorder.latency
    return {
        "ticks": float(n),
        "period_error_p50_us": float(np.percentile(error, 50) * 1e6),
        "period_error_p99_us": float(np.percentile(error, 99) * 1e6),
        "period_error_max_us": float(error.max() * 1e6),
        "missed_ticks_percent": max(0.0, 100.0 * (1.0 - n / (seconds * rate_hz))),
        "compute_p99_us": float(np.percentile(computes, 99) * 1e6) if n else 0.0,
        "overruns": float(int(np.count_nonzero(periods > 1.5 * period))),
        "can_rx_latency_p99_us": latency.quantile(0.99) * 1e6,
        "can_rx_latency_max_us": latency.max_s * 1e6,
        "cpu_load_percent": recorder.cpu_s / recorder.wall_s * 100.0 if recorder.wall_s > 0 else 0.0,
    }


def _measure_interleaved(
    runners: dict[str, Runner], work: Callable[[], object], seconds: float, rate_hz: float,
    probe: _CanProbe, chunk_s: float = 5.0,
) -> dict[str, dict[str, float]]:
    """Run every variant for `seconds` in turns of `chunk_s`, so all of them see the same machine load."""
    chunk = min(chunk_s, seconds)
    rounds = max(1, math.ceil(seconds / chunk - 1e-9))
    recorders = {name: _Recorder(work, int(rounds * chunk * rate_hz * 1.5) + 10) for name in runners}
    for _ in range(rounds):
        for name, runner in runners.items():
            _run_chunk(runner, recorders[name], chunk, probe)
    return {name: _figures(rec, rounds * chunk, rate_hz) for name, rec in recorders.items()}


#: Our loop at normal priority: what is compared with SoftRealtimeLoop like for like, and what the
#: margin sweep uses (a busy spin under SCHED_FIFO would take a whole core from everyone else).
NORMAL_PRIORITY = RealtimeOptions(manage_gc=True, timer_slack_ns=1000)


def _deadline_runner(
    rate_hz: float,
    clock: MonotonicClock,
    realtime: RealtimeOptions = NORMAL_PRIORITY,
    companions: Sequence[threading.Thread] = (),
) -> Callable[[_Recorder, float], None]:
    def run_loop(recorder: _Recorder, seconds: float) -> None:
        loop = DeadlineLoop(rate_hz, clock=clock, realtime=realtime, companions=companions)
        loop.run(lambda start: recorder(), duration_s=seconds)

    return run_loop


def _fifo_permitted() -> bool:
    session = RealtimeSession(RealtimeOptions(fifo_priority=1, manage_gc=False))
    session.enter()
    permitted = session.fifo_applied
    session.exit()
    return permitted


def _soft_realtime_runner(rate_hz: float) -> Callable[[_Recorder, float], None]:
    from opensourceleg.utilities.softrealtimeloop import SoftRealtimeLoop

    def run_loop(recorder: _Recorder, seconds: float) -> None:
        saved = {sig: signal.getsignal(sig) for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)}
        try:
            loop = SoftRealtimeLoop(dt=1.0 / rate_hz, report=False)
            end = time.perf_counter() + seconds
            for _ in loop:
                if not recorder() or time.perf_counter() >= end:
                    loop.stop()
        finally:
            for sig, handler in saved.items():  # it replaces the process's signal handlers
                signal.signal(sig, handler)

    return run_loop


def run(
    seconds: float, rate_hz: float, *, work: Callable[[], object] | None = None, sweep: bool = True
) -> list[Figure]:
    """Figures for both loops at `rate_hz`, each run for `seconds`, then the margin sweep."""
    if threading.current_thread() is not threading.main_thread():
        raise RuntimeError("bench_loop.run must be called from the main thread (SoftRealtimeLoop signals)")
    probe = _CanProbe()
    try:
        tick = work if work is not None else default_work(probe)
        runners: dict[str, Runner] = {
            "ours": _deadline_runner(rate_hz, MonotonicClock()),
            "theirs": _soft_realtime_runner(rate_hz),
        }
        if _fifo_permitted():
            fifo = RealtimeOptions.for_controller()
            receiver = notifier_threads(probe.notifier)
            runners["ours_fifo"] = _deadline_runner(rate_hz, MonotonicClock(), fifo, receiver)
        results = _measure_interleaved(runners, tick, seconds, rate_hz, probe)
        sweep_s = min(5.0, seconds / 10.0)
        swept: list[tuple[str, dict[str, float]]] = []
        if sweep:
            variants: dict[str, Runner] = {
                f"margin {m * 1e6:.0f} us": _deadline_runner(rate_hz, MonotonicClock(spin_margin_s=m))
                for m in SWEEP_MARGINS_S
            }
            variants["busy spin"] = _deadline_runner(rate_hz, BusySpinClock())
            swept = list(_measure_interleaved(variants, tick, sweep_s, rate_hz, probe, chunk_s=1.0).items())
    finally:
        probe.close()
    ours, theirs, ours_fifo = results["ours"], results["theirs"], results.get("ours_fifo")

    work_name = "given tick" if work is not None else "stand-in tick (CAN frame, 6-state update, row pack)"
    margin_us = DEFAULT_SPIN_MARGIN_S * 1e6
    turn_s = min(5.0, seconds)
    base = f"{rate_hz:g} Hz, {work_name}, {seconds:g} s in turns of {turn_s:g} s, margin {margin_us:.0f} us"
    units = {"ticks": "ticks", "overruns": "ticks", "cpu_load_percent": "%", "missed_ticks_percent": "%"}
    figures: list[Figure] = []
    runs = [(ours, f"{base}, normal priority, both loops alike")]
    if ours_fifo is not None:
        runs.append((ours_fifo, f"{base}, SCHED_FIFO 80 loop + 75 CAN receive thread (for_controller), "
                     "anchor at normal priority"))
    for result, condition in runs:
        for name, value in result.items():
            figures.append({
                "bench": "loop", "figure": name, "value": value, "unit": units.get(name, "us"),
                "condition": condition, "anchor": ANCHOR, "anchor_value": theirs[name],
            })
    if swept:
        reference = swept[0][1]
        for label, result in swept:
            for name in ("period_error_p99_us", "can_rx_latency_p99_us", "cpu_load_percent"):
                figures.append({
                    "bench": "loop", "figure": f"sweep_{name}", "value": result[name],
                    "unit": units.get(name, "us"),
                    "condition": f"{rate_hz:g} Hz, {label}, normal priority, {sweep_s:g} s in turns of "
                    f"{min(1.0, sweep_s):g} s",
                    "anchor": "pure sleep (margin 0 us)", "anchor_value": reference[name],
                })
    return figures


if __name__ == "__main__":
    import argparse

    from bench.cli import format_table

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--no-sweep", action="store_true")
    args = parser.parse_args()
    print(format_table(run(args.seconds, args.rate, sweep=not args.no_sweep)))
