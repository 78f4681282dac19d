"""The deadline loop on a manual clock: deadlines on the grid, overruns, skips, no drift."""

from __future__ import annotations

import gc
import math
import os
import threading
import time

import pytest

from controller.loop import DeadlineLoop, ManualClock, MonotonicClock, RealtimeOptions, TickStart


def test_deadlines_stay_on_the_absolute_grid_despite_jitter() -> None:
    clock = ManualClock(start_s=10.0, oversleep_s=37e-6)
    loop = DeadlineLoop(1000.0, clock=clock)
    starts: list[TickStart] = []

    def tick(start: TickStart) -> None:
        starts.append(start)
        clock.advance(200e-6 + (start.index % 7) * 50e-6)  # uneven compute time

    stats = loop.run(tick, max_ticks=10_000)
    assert stats.ticks == 10_000
    assert stats.overruns == 0
    assert starts[0].lateness_s == 0.0  # the first deadline is "now"
    for s in starts[1:]:
        assert s.deadline_s == pytest.approx(10.0 + s.index * 1e-3, abs=1e-9)
        assert s.lateness_s == pytest.approx(37e-6, abs=1e-9)
    # no drift: after 10 000 ticks the last start is exactly on its grid point plus the wake-up lag
    assert starts[-1].t_s == pytest.approx(9.999 + 37e-6, abs=1e-9)
    assert stats.lateness.max_s == pytest.approx(37e-6, abs=1e-9)
    assert stats.lateness.p50_s == pytest.approx(38e-6, abs=1.01e-6)  # 1 us bins, upper edge


def test_relative_sleeping_would_drift_but_the_loop_does_not() -> None:
    clock = ManualClock(oversleep_s=100e-6)
    loop = DeadlineLoop(200.0, clock=clock)
    loop.run(lambda s: clock.advance(1e-3), max_ticks=2000)
    last = loop.last
    assert last is not None
    # 2000 ticks × 100 us of oversleep would be 0.2 s of drift with "sleep(T - compute)"
    assert last.start_s - last.index * 5e-3 == pytest.approx(100e-6, abs=1e-9)


def test_overruns_are_flagged_and_counted_in_a_row() -> None:
    clock = ManualClock()
    loop = DeadlineLoop(1000.0, clock=clock)
    slow = {3, 4, 5, 9}

    def tick(start: TickStart) -> None:
        clock.advance(1.4e-3 if start.index in slow else 0.3e-3)

    stats = loop.run(tick, max_ticks=12)
    timings = loop.recent()
    flags = [t.overrun for t in timings]
    assert [t.index for t in timings if t.overrun] == [3, 4, 5, 9]
    assert flags.count(True) == stats.overruns == 4
    assert [t.consecutive_overruns for t in timings if t.overrun] == [1, 2, 3, 1]
    assert stats.max_consecutive_overruns == 3
    # the tick after an overrun starts late, not on a new grid
    after = timings[4]
    assert after.lateness_s == pytest.approx(0.4e-3, abs=1e-9)
    # three slow ticks in a row lose 1.2 periods: one grid point is skipped, the phase is kept
    assert stats.skipped_ticks == 1
    assert timings[6].index == 7 and timings[6].skipped_ticks == 1
    assert timings[6].lateness_s == pytest.approx(0.2e-3, abs=1e-9)


def test_a_long_stall_skips_grid_points_instead_of_bursting() -> None:
    clock = ManualClock()
    loop = DeadlineLoop(1000.0, clock=clock)

    def tick(start: TickStart) -> None:
        clock.advance(3.5e-3 if start.index == 2 else 0.1e-3)

    loop.run(tick, max_ticks=6)
    timings = loop.recent()
    assert [t.index for t in timings] == [0, 1, 2, 5, 6, 7]
    assert timings[3].skipped_ticks == 2
    assert timings[3].lateness_s == pytest.approx(0.5e-3, abs=1e-9)
    assert timings[4].lateness_s == pytest.approx(0.0, abs=1e-9)
    assert loop.stats().skipped_ticks == 2


def test_exact_period_compute_is_not_an_overrun() -> None:
    clock = ManualClock()
    loop = DeadlineLoop(500.0, clock=clock)
    stats = loop.run(lambda s: clock.advance(2e-3), max_ticks=50)
    assert stats.overruns == 0


def test_tick_receives_the_previous_timing_and_can_stop_the_loop() -> None:
    clock = ManualClock()
    loop = DeadlineLoop(200.0, clock=clock)
    seen: list[TickStart] = []

    def tick(start: TickStart) -> bool:
        seen.append(start)
        clock.advance(1e-3)
        return start.index < 4

    stats = loop.run(tick)
    assert stats.ticks == 5
    assert seen[0].previous is None
    prev = seen[3].previous
    assert prev is not None and prev.index == 2
    assert prev.compute_s == pytest.approx(1e-3)
    assert seen[3].period_s == pytest.approx(5e-3)


def test_duration_and_stop_from_another_thread() -> None:
    clock = ManualClock()
    loop = DeadlineLoop(1000.0, clock=clock)
    assert loop.run(lambda s: None, duration_s=0.1).ticks == 100

    # On the real clock, stopped from another thread once it has ticked (not after a fixed time:
    # a loaded machine may run a 1 kHz loop only a few times in 50 ms).
    real = DeadlineLoop(1000.0)
    ticked = threading.Event()
    stopped_at: list[float] = []

    def stop_once_ticked() -> None:
        assert ticked.wait(60.0)
        stopped_at.append(time.perf_counter())
        real.stop()

    stopper = threading.Thread(target=stop_once_ticked)
    stopper.start()
    calls: list[int] = []

    def tick(s: object) -> None:
        calls.append(1)
        if len(calls) > 10:
            ticked.set()

    stats = real.run(tick)
    returned_at = time.perf_counter()
    stopper.join()
    assert stats.ticks > 10
    assert returned_at - stopped_at[0] < 1.0  # the stop ends the loop within a tick or so


def test_history_is_bounded() -> None:
    clock = ManualClock()
    loop = DeadlineLoop(1000.0, clock=clock, history=100)
    loop.run(lambda s: clock.advance(1e-4), max_ticks=5000)
    assert len(loop.recent()) == 100
    assert loop.recent()[-1].index == 4999
    assert loop.stats().ticks == 5000


def test_gc_is_disabled_during_the_loop_and_collected_in_slack() -> None:
    clock = ManualClock()
    loop = DeadlineLoop(1000.0, clock=clock, realtime=RealtimeOptions(manage_gc=True, full_every_ticks=10))
    was_enabled = gc.isenabled()
    inside: list[bool] = []

    def tick(start: TickStart) -> None:
        inside.append(gc.isenabled())
        clock.advance(0.8e-3 if start.index % 2 else 0.1e-3)  # odd ticks leave too little slack

    stats = loop.run(tick, max_ticks=100)
    assert not any(inside)
    assert gc.isenabled() == was_enabled
    assert stats.gc_collections == 50


def test_fifo_request_is_applied_or_skipped_logged_and_undone(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level("INFO")
    before = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
    clock = ManualClock()
    policies: list[int] = []
    loop = DeadlineLoop(1000.0, clock=clock, realtime=RealtimeOptions(fifo_priority=10, manage_gc=False))
    assert loop.run(lambda s: policies.append(os.sched_getscheduler(0)), max_ticks=3).ticks == 3
    if "not permitted" in caplog.text:
        assert policies == [before[0]] * 3
    else:
        assert "runs SCHED_FIFO at priority 10" in caplog.text
        assert policies == [os.SCHED_FIFO] * 3
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before


@pytest.mark.parametrize("rate", [0.0, -5.0, math.nan, math.inf, 5000.0])
def test_bad_rates_are_refused_with_the_limit(rate: float) -> None:
    with pytest.raises(ValueError, match=r"rate_hz=.*\[1.0, 1000.0\] Hz"):
        DeadlineLoop(rate)


def test_monotonic_clock_wakes_at_or_after_the_deadline() -> None:
    clock = MonotonicClock(spin_margin_s=200e-6)
    for _ in range(20):
        deadline = clock.now() + 1e-3
        clock.sleep_until(deadline)
        assert clock.now() >= deadline
    with pytest.raises(ValueError, match="spin_margin_s"):
        MonotonicClock(spin_margin_s=-1.0)
