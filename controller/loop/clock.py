"""Clocks for the real-time loop: the machine's monotonic clock, and a manual clock for tests.

The loop never reads the time or sleeps by itself; it asks a `Clock`, so tests (and lock-step
simulation) can step time deterministically.
"""

from __future__ import annotations

import math
import os
import time
from typing import Protocol

#: Default time woken early before a deadline, then yielded away until the deadline.
#: Chosen from the margin sweep of bench/bench_loop.py (5 s per margin, normal priority, shared
#: 2-core machine at load 4-8, so every figure is noisy): a 100 us margin cut the p99 period error
#: from 340 to 26 us at 200 Hz and from 136 to 9 us at 1 kHz against pure sleep, for +2 % (200 Hz)
#: and +7 % (1 kHz) of a core. Wider margins bought little (300 us: 17 and 7 us) at 12 % and 46 %
#: of a core; a pure busy spin took 93 % of a core and delayed python-can's receive thread by
#: 100-185 ms at p99 (pure sleep: 1-2 ms, also the machine's load). Under heavier load all margins
#: showed p99 errors of several ms at normal priority: SCHED_FIFO is what removes those.
DEFAULT_SPIN_MARGIN_S = 100e-6


class Clock(Protocol):
    """Time source and sleeper of the loop, in seconds on a monotonic scale."""

    def now(self) -> float:
        """Current time, s."""
        ...

    def sleep_until(self, deadline_s: float) -> None:
        """Return at `deadline_s` or as soon after as possible (at once if it has passed)."""
        ...


class MonotonicClock:
    """The machine's monotonic clock: sleep until shortly before the deadline, then yield-spin.

    Pure busy-spinning holds the GIL for the interpreter's whole switch interval (5 ms) and starves
    python-can's receive thread; pure sleeping wakes up to ~50 us late (timer slack and scheduling),
    more on a loaded machine.
    So the clock sleeps until `spin_margin_s` before the deadline and then loops on
    `os.sched_yield()`, which releases the GIL and the CPU on every pass.
    """

    def __init__(self, spin_margin_s: float = DEFAULT_SPIN_MARGIN_S) -> None:
        if not (math.isfinite(spin_margin_s) and 0.0 <= spin_margin_s <= 0.1):
            raise ValueError(f"spin_margin_s={spin_margin_s!r} must lie in [0, 0.1] s")
        self.spin_margin_s = spin_margin_s
        self._yield = getattr(os, "sched_yield", None) or (lambda: time.sleep(0))

    def now(self) -> float:
        return time.perf_counter()

    def sleep_until(self, deadline_s: float) -> None:
        now = time.perf_counter
        remaining = deadline_s - self.spin_margin_s - now()
        if remaining > 0.0:
            time.sleep(remaining)
        spin_yield = self._yield
        while now() < deadline_s:
            spin_yield()


class ManualClock:
    """A clock that only moves when told: `advance()` from the tick, `sleep_until()` from the loop.

    `oversleep_s` makes every sleep wake that much late, to exercise lateness accounting.
    """

    def __init__(self, start_s: float = 0.0, oversleep_s: float = 0.0) -> None:
        self._now_s = start_s
        self.oversleep_s = oversleep_s
        self.sleeps = 0

    def now(self) -> float:
        return self._now_s

    def advance(self, seconds: float) -> None:
        if seconds < 0.0 or not math.isfinite(seconds):
            raise ValueError(f"seconds={seconds!r}: a monotonic clock only moves forward")
        self._now_s += seconds

    def sleep_until(self, deadline_s: float) -> None:
        self.sleeps += 1
        if deadline_s > self._now_s:
            self._now_s = deadline_s + self.oversleep_s
