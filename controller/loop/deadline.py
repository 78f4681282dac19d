"""The deadline-scheduled control loop (200 Hz as in CEP 2015 sec. 4, up to 1 kHz).

Tick k is scheduled at the absolute deadline t0 + k·T, never at "previous start + T", so sleep and
compute jitter never accumulate into drift. A tick that ends after the next deadline is an overrun;
the next tick then starts at once (late), and if the loop has fallen a whole period or more behind,
the missed grid points are skipped (counted, not run back to back) so the loop keeps its phase.

The clock is injected (`Clock`): `MonotonicClock` on the machine, `ManualClock` in tests.
"""

from __future__ import annotations

import gc
import logging
import math
import threading
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from controller.loop.clock import Clock, MonotonicClock
from controller.loop.realtime import RealtimeOptions, RealtimeSession
from controller.loop.stats import LoopStats, RunningHistogram

log = logging.getLogger(__name__)

#: Clock resolution below which two instants count as equal (float rounding on long runs).
_EPSILON_S = 1e-9
#: Rates the loop accepts: the paper's 200 Hz and faster, up to 1 kHz (settings allow 100 Hz and up).
MIN_RATE_HZ = 1.0
MAX_RATE_HZ = 1000.0


@dataclass(frozen=True, slots=True)
class TickTiming:
    """How one tick went, in seconds on the loop's clock."""

    index: int  # grid index k: the tick was due at t0 + k·T
    deadline_s: float
    start_s: float
    period_s: float  # start − previous start (the nominal period for the first tick)
    lateness_s: float  # start − deadline, ≥ 0 on a real clock
    compute_s: float  # time spent in the tick function
    overrun: bool  # the tick ended after the next deadline
    consecutive_overruns: int  # overruns in a row, this one included (0 when on time)
    skipped_ticks: int  # grid points skipped just before this tick


@dataclass(frozen=True, slots=True)
class TickStart:
    """What the tick function is told when it starts."""

    index: int
    t_s: float  # start − t0: the controller's clock since the loop started
    deadline_s: float
    lateness_s: float
    period_s: float
    previous: TickTiming | None  # the tick before, with its compute time and overrun flag


#: The work of one tick; return False to end the loop (None or True: carry on).
TickFunction = Callable[[TickStart], bool | None]


class DeadlineLoop:
    """Runs a tick function on an absolute deadline grid and keeps bounded timing statistics.

    Thread-safety: `run()` in one thread; `stop()`, `stats()` and `recent()` from any thread.
    """

    def __init__(
        self,
        rate_hz: float,
        *,
        clock: Clock | None = None,
        realtime: RealtimeOptions | None = None,
        companions: Sequence[threading.Thread] = (),
        history: int = 4096,
    ) -> None:
        if not (math.isfinite(rate_hz) and MIN_RATE_HZ <= rate_hz <= MAX_RATE_HZ):
            raise ValueError(f"rate_hz={rate_hz!r} must lie in [{MIN_RATE_HZ}, {MAX_RATE_HZ}] Hz")
        if history < 1:
            raise ValueError(f"history={history} must be at least 1 tick")
        self.rate_hz = rate_hz
        self.period_s = 1.0 / rate_hz
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        self.realtime = realtime if realtime is not None else RealtimeOptions(manage_gc=False)
        #: Threads the tick depends on (the CAN receive thread), raised with the loop when permitted.
        self.companions = tuple(companions)
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._recent: deque[TickTiming] = deque(maxlen=history)
        self._lateness = RunningHistogram()
        self._period_error = RunningHistogram()
        self._compute = RunningHistogram()
        self._ticks = 0
        self._overruns = 0
        self._skipped = 0
        self._max_consecutive = 0
        self._gc_collections = 0
        self.t0_s: float | None = None

    def stop(self) -> None:
        """Ask the loop to end after the current tick (safe from any thread or a signal handler)."""
        self._stop.set()

    @property
    def last(self) -> TickTiming | None:
        with self._lock:
            return self._recent[-1] if self._recent else None

    def recent(self, n: int | None = None) -> list[TickTiming]:
        """The last `n` ticks (at most `history`), oldest first."""
        with self._lock:
            items = list(self._recent)
        return items if n is None else items[-n:]

    def stats(self) -> LoopStats:
        with self._lock:
            return LoopStats(
                ticks=self._ticks,
                overruns=self._overruns,
                skipped_ticks=self._skipped,
                max_consecutive_overruns=self._max_consecutive,
                lateness=self._lateness.summary(),
                period_error=self._period_error.summary(),
                compute=self._compute.summary(),
                gc_collections=self._gc_collections,
            )

    def run(
        self, tick: TickFunction, *, max_ticks: int | None = None, duration_s: float | None = None
    ) -> LoopStats:
        """Run until `stop()`, the tick returns False, `max_ticks` ticks ran or `duration_s` passed."""
        if max_ticks is not None and max_ticks < 0:
            raise ValueError(f"max_ticks={max_ticks} must not be negative")
        if duration_s is not None and not (math.isfinite(duration_s) and duration_s >= 0.0):
            raise ValueError(f"duration_s={duration_s!r} must be a finite, non-negative time")
        self._stop.clear()
        session = RealtimeSession(self.realtime, self.companions)
        session.enter()
        try:
            self._run(tick, max_ticks, duration_s)
        finally:
            session.exit()
        return self.stats()

    def _run(self, tick: TickFunction, max_ticks: int | None, duration_s: float | None) -> None:
        clock = self.clock
        period = self.period_s
        manage_gc = self.realtime.manage_gc
        gc_min_slack = self.realtime.gc_min_slack_fraction * period
        full_every = self.realtime.full_every_ticks
        t0 = clock.now()
        self.t0_s = t0
        end_s = math.inf if duration_s is None else t0 + duration_s
        k = 0
        ran = 0
        consecutive = 0
        previous: TickTiming | None = None
        while not self._stop.is_set() and (max_ticks is None or ran < max_ticks):
            deadline = t0 + k * period
            if deadline >= end_s:
                break
            clock.sleep_until(deadline)
            start = clock.now()
            skipped = 0
            behind = math.floor((start - deadline + _EPSILON_S) / period)
            if behind >= 1:  # a whole period or more lost: keep the phase, do not run catch-up ticks
                skipped = behind
                k += behind
                deadline = t0 + k * period
            measured_period = period if previous is None else start - previous.start_s
            result = tick(TickStart(k, start - t0, deadline, start - deadline, measured_period, previous))
            end = clock.now()
            next_deadline = t0 + (k + 1) * period
            overrun = end > next_deadline + _EPSILON_S
            consecutive = consecutive + 1 if overrun else 0
            timing = TickTiming(
                index=k,
                deadline_s=deadline,
                start_s=start,
                period_s=measured_period,
                lateness_s=start - deadline,
                compute_s=end - start,
                overrun=overrun,
                consecutive_overruns=consecutive,
                skipped_ticks=skipped,
            )
            self._record(timing, first=previous is None)
            previous = timing
            ran += 1
            k += 1
            if result is False:
                break
            if manage_gc and next_deadline - clock.now() >= gc_min_slack:
                gc.collect(1 if ran % full_every == 0 else 0)
                self._gc_collections += 1

    def _record(self, timing: TickTiming, *, first: bool) -> None:
        with self._lock:
            self._recent.append(timing)
            self._ticks += 1
            self._lateness.add(timing.lateness_s)
            if not first:
                self._period_error.add(abs(timing.period_s - self.period_s))
            self._compute.add(timing.compute_s)
            if timing.overrun:
                self._overruns += 1
                if timing.consecutive_overruns > self._max_consecutive:
                    self._max_consecutive = timing.consecutive_overruns
            self._skipped += timing.skipped_ticks
