"""Operating-system measures and the bounded statistics of the loop."""

from __future__ import annotations

import random
import sys

import numpy as np
import pytest

from controller.loop import DeadlineLoop, ManualClock, RealtimeOptions, RealtimeSession, RunningHistogram
from controller.loop.realtime import _PR_GET_TIMERSLACK


def test_histogram_quantiles_match_numpy_to_one_bin() -> None:
    rng = random.Random(3)
    values = [rng.expovariate(1 / 200e-6) for _ in range(20_000)] + [0.5]  # one far overflow
    hist = RunningHistogram(bin_s=1e-6, range_s=0.02)
    for v in values:
        hist.add(v)
    for q in (0.5, 0.9, 0.99):
        exact = float(np.quantile(values, q, method="inverted_cdf"))
        assert exact <= hist.quantile(q) <= exact + 1e-6
    assert hist.quantile(1.0) == hist.max_s == 0.5
    assert hist.count == len(values)
    assert len(hist._counts) == 20_001  # memory fixed by the range, not by the number of samples
    with pytest.raises(ValueError, match=r"q=1.5 must lie in \[0, 1\]"):
        hist.quantile(1.5)
    assert RunningHistogram().summary().p99_s == 0.0


def test_switch_interval_and_timer_slack_are_set_and_restored() -> None:
    import ctypes

    libc = ctypes.CDLL(None)
    before_slack = libc.prctl(_PR_GET_TIMERSLACK, 0, 0, 0, 0)
    before_interval = sys.getswitchinterval()
    seen: list[tuple[float, int]] = []
    clock = ManualClock()
    loop = DeadlineLoop(
        1000.0, clock=clock, realtime=RealtimeOptions(switch_interval_s=2e-4, timer_slack_ns=1000)
    )
    loop.run(lambda s: seen.append((sys.getswitchinterval(), libc.prctl(_PR_GET_TIMERSLACK, 0, 0, 0, 0))),
             max_ticks=2)
    assert seen[0][0] == pytest.approx(2e-4)
    assert seen[0][1] == 1000
    assert sys.getswitchinterval() == before_interval
    assert libc.prctl(_PR_GET_TIMERSLACK, 0, 0, 0, 0) == before_slack


def test_affinity_is_applied_when_permitted_and_restored() -> None:
    import os

    before = os.sched_getaffinity(0)
    cpu = min(before)
    session = RealtimeSession(RealtimeOptions(cpu_affinity=frozenset({cpu}), manage_gc=False))
    session.enter()
    try:
        assert session.affinity_applied
        assert os.sched_getaffinity(0) == {cpu}
    finally:
        session.exit()
    assert os.sched_getaffinity(0) == before


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"fifo_priority": 0}, "fifo_priority=0 must lie in"),
        ({"gc_min_slack_fraction": 2.0}, "gc_min_slack_fraction=2.0"),
        ({"switch_interval_s": 1.0}, "switch_interval_s=1.0"),
        ({"timer_slack_ns": 0}, "timer_slack_ns=0"),
        ({"full_every_ticks": 0}, "full_every_ticks=0"),
    ],
)
def test_bad_options_are_refused_naming_the_field(options: dict[str, float], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        RealtimeOptions(**options)  # type: ignore[arg-type]


def test_companion_threads_are_raised_with_the_loop_and_restored() -> None:
    import os
    import threading
    import uuid

    import can

    from controller.loop import notifier_threads

    bus = can.Bus(interface="virtual", channel=f"genu-loop-{uuid.uuid4().hex}")
    notifier = can.Notifier(bus, [], timeout=0.05)
    try:
        readers = notifier_threads(notifier)
        assert len(readers) == 1 and readers[0].is_alive()
        tid = readers[0].native_id
        assert tid is not None
        before = (os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority)
        seen: list[int] = []
        loop = DeadlineLoop(1000.0, clock=ManualClock(), companions=readers,
                            realtime=RealtimeOptions(companion_fifo_priority=5, manage_gc=False))
        loop.run(lambda s: seen.append(os.sched_getscheduler(tid)), max_ticks=2)
        session = RealtimeSession(RealtimeOptions(companion_fifo_priority=5, manage_gc=False), readers)
        session.enter()
        permitted = session.companions_raised == 1
        session.exit()
        assert seen == [os.SCHED_FIFO if permitted else before[0]] * 2
        assert (os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority) == before
        assert notifier_threads(object()) == []
        assert threading.current_thread() not in readers
    finally:
        notifier.stop()
        bus.shutdown()


def _fifo_permitted() -> bool:
    session = RealtimeSession(RealtimeOptions(fifo_priority=1, manage_gc=False))
    session.enter()
    permitted = session.fifo_applied
    session.exit()
    return permitted


def test_loop_thread_runs_fifo_and_threads_it_starts_inherit_it() -> None:
    """What app.py relies on: a worker the tick starts (a calibration procedure) is real-time too."""
    import os
    import threading

    if not _fifo_permitted():
        pytest.skip("SCHED_FIFO is not permitted for this process")
    before = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
    seen: list[tuple[int, int]] = []

    def worker() -> None:
        seen.append((os.sched_getscheduler(0), os.sched_getparam(0).sched_priority))

    def tick(start: object) -> None:
        seen.append((os.sched_getscheduler(0), os.sched_getparam(0).sched_priority))
        thread = threading.Thread(target=worker)
        thread.start()
        thread.join()

    options = RealtimeOptions(fifo_priority=7, manage_gc=False)
    loop = DeadlineLoop(1000.0, clock=ManualClock(), realtime=options)
    loop.run(tick, max_ticks=1)
    assert seen == [(os.SCHED_FIFO, 7), (os.SCHED_FIFO, 7)]
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before


def test_a_frozen_heap_leaves_the_collector_on_and_a_full_collection_little_to_scan() -> None:
    """`genu sim` freezes its heap once it is set up: its automatic full collections then scan what
    was allocated since, not every module's objects (docs/safety.md, why stale feedback tripped)."""
    import gc

    before = len(gc.get_objects())
    session = RealtimeSession(RealtimeOptions(manage_gc=False, freeze_heap=True))
    session.enter()
    try:
        assert gc.isenabled()
        assert gc.get_freeze_count() >= before // 2
        assert len(gc.get_objects()) < before // 10  # what a full collection still scans
    finally:
        session.exit()
    assert gc.get_freeze_count() == 0
    assert len(gc.get_objects()) >= before // 2
