"""Operating-system and interpreter measures that keep the tick on time.

- SCHED_FIFO priority and CPU affinity, when the process is permitted (root, CAP_SYS_NICE or an
  rtprio limit); otherwise the loop runs at normal priority and says so once in the log.
- SCHED_FIFO for companion threads the tick depends on, one step below the loop: above all the
  python-can receive thread. Raising the loop alone made things worse for CAN on a loaded machine
  (bench/bench_loop.py runners, 1 kHz, 15 s in turns: receive latency p99 7.3 ms with only the
  loop raised, 0.18 ms with the receive thread raised too, 1.4 ms with neither), because the
  receive thread then waits both for a CPU and for the GIL held by a loop that wins the CPU back.
- The thread's timer slack (Linux prctl PR_SET_TIMERSLACK, allowed without privileges): the kernel
  may otherwise defer a sleeping thread's wake-up by 50 us to batch timers.
- The interpreter's GIL switch interval: a woken loop waits up to one interval (5 ms by default)
  for the GIL while another thread computes in Python. With only the CAN receive thread beside it,
  shorter intervals (50-500 us) showed no measurable benefit; with a worker computing at start-up
  (the design checks of the other torque controllers) they do, so `for_controller` asks 0.5 ms.
- Garbage collection kept out of the tick: after start-up the heap is collected once and frozen
  (`gc.freeze()`, so the long-lived objects of the controller are never scanned again), the automatic
  collector is disabled, and the loop runs `gc.collect(0)` itself in the slack after a tick when
  enough time is left before the next deadline. The young generation of a controller tick is small,
  so that collection takes tens of microseconds; an older-generation pass runs every
  `full_every_ticks` ticks, again only in slack. Most per-tick garbage is freed by reference counting
  and never needs the collector at all.
"""

from __future__ import annotations

import contextlib
import ctypes
import gc
import logging
import os
import sys
import threading
from collections.abc import Sequence
from dataclasses import dataclass

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class RealtimeOptions:
    """What to ask of the operating system and the collector; None / False leaves it alone."""

    fifo_priority: int | None = None  # 1..99; SCHED_FIFO when permitted
    cpu_affinity: frozenset[int] | None = None
    manage_gc: bool = True
    #: SCHED_FIFO priority of the companion threads (e.g. the CAN receive thread), when permitted.
    companion_fifo_priority: int | None = None
    #: Timer slack of the loop thread, ns (Linux); None leaves the kernel's 50 us.
    timer_slack_ns: int | None = None
    #: sys.setswitchinterval while the loop runs; None leaves the interpreter's 5 ms.
    switch_interval_s: float | None = None
    #: Run a young-generation collection only when at least this share of the period is left.
    gc_min_slack_fraction: float = 0.3
    #: Every this many ticks, collect generation 1 instead of 0 (still only in slack).
    full_every_ticks: int = 1000
    #: Without `manage_gc` (a process with no loop to collect in its slack, e.g. `genu sim`): collect
    #: once and freeze the heap, leaving the automatic collector on. Its full collections then scan
    #: only what was allocated since: in `genu sim` one scanned all 50 000 objects and held the GIL
    #: 18-29 ms (every thread of the simulated drive stopped, its TPDOs late), after it 0.07 ms.
    freeze_heap: bool = False

    @classmethod
    def for_controller(cls) -> RealtimeOptions:
        """What the controller process asks for: SCHED_FIFO 80 for the loop and 75 for its companion
        threads, 1 us timer slack, a 0.5 ms GIL switch interval, GC managed.

        Linux applies a policy per thread, so pass every other Python thread of the process as a
        companion (controller/app.py `controller_threads`: the CAN receive thread, see
        `notifier_threads`, the link's estop listener, workers): one left at normal priority can be
        preempted while it holds the GIL and stall the loop. Threads the loop starts inherit its policy.
        """
        return cls(
            fifo_priority=80,
            companion_fifo_priority=75,
            manage_gc=True,
            timer_slack_ns=1000,
            # A worker computing in Python (a design check) keeps the GIL for a whole switch interval
            # before the woken loop gets it: 0.5 ms instead of 5 ms bounds that lateness.
            switch_interval_s=0.0005,
        )

    def __post_init__(self) -> None:
        if self.fifo_priority is not None and not 1 <= self.fifo_priority <= 99:
            raise ValueError(f"fifo_priority={self.fifo_priority} must lie in [1, 99]")
        if self.companion_fifo_priority is not None and not 1 <= self.companion_fifo_priority <= 99:
            raise ValueError(f"companion_fifo_priority={self.companion_fifo_priority} must lie in [1, 99]")
        if not 0.0 <= self.gc_min_slack_fraction <= 1.0:
            raise ValueError(f"gc_min_slack_fraction={self.gc_min_slack_fraction} must lie in [0, 1]")
        if self.switch_interval_s is not None and not 1e-5 <= self.switch_interval_s <= 0.1:
            raise ValueError(f"switch_interval_s={self.switch_interval_s} must lie in [1e-05, 0.1] s")
        if self.timer_slack_ns is not None and not 1 <= self.timer_slack_ns <= 1_000_000:
            raise ValueError(f"timer_slack_ns={self.timer_slack_ns} must lie in [1, 1000000] ns")
        if self.full_every_ticks < 1:
            raise ValueError(f"full_every_ticks={self.full_every_ticks} must be at least 1")


_PR_SET_TIMERSLACK = 29
_PR_GET_TIMERSLACK = 30


def _set_timer_slack(slack_ns: int) -> int | None:
    """Set this thread's timer slack; the previous value, or None where it is not supported."""
    if not sys.platform.startswith("linux"):
        log.info("timer slack is a Linux setting; skipped")
        return None
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        old = int(libc.prctl(_PR_GET_TIMERSLACK, 0, 0, 0, 0))
        if old < 0 or libc.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(slack_ns), 0, 0, 0) != 0:
            log.info("timer slack not permitted (errno %d); skipped", ctypes.get_errno())
            return None
    except (OSError, AttributeError) as exc:
        log.info("timer slack not available (%s); skipped", exc)
        return None
    return old


class RealtimeSession:
    """Applies `RealtimeOptions` on `enter()` and puts everything back on `exit()`."""

    def __init__(self, options: RealtimeOptions, companions: Sequence[threading.Thread] = ()) -> None:
        self.options = options
        self.companions = tuple(companions)
        self._old_companion_policies: list[tuple[int, int, int]] = []  # native id, policy, priority
        self.companions_raised = 0
        self.fifo_applied = False
        self.affinity_applied = False
        self._old_policy: tuple[int, int] | None = None
        self._old_affinity: set[int] | None = None
        self._gc_was_enabled = gc.isenabled()
        self._gc_managed = False
        self._heap_frozen = False
        self._old_switch_interval: float | None = None
        self._old_timer_slack_ns: int | None = None

    def enter(self) -> None:
        opts = self.options
        if opts.fifo_priority is not None:
            self._set_fifo(opts.fifo_priority)
        if opts.cpu_affinity is not None:
            self._set_affinity(set(opts.cpu_affinity))
        if opts.companion_fifo_priority is not None:
            for thread in self.companions:
                self._raise_companion(thread, opts.companion_fifo_priority)
        if opts.timer_slack_ns is not None:
            self._old_timer_slack_ns = _set_timer_slack(opts.timer_slack_ns)
        if opts.switch_interval_s is not None:
            self._old_switch_interval = sys.getswitchinterval()
            sys.setswitchinterval(opts.switch_interval_s)
        if opts.manage_gc:
            self._gc_was_enabled = gc.isenabled()
            gc.collect()
            gc.freeze()
            gc.disable()
            self._gc_managed = True
        elif opts.freeze_heap:
            gc.collect()
            gc.freeze()
            self._heap_frozen = True

    def exit(self) -> None:
        for native_id, policy, priority in self._old_companion_policies:
            with contextlib.suppress(OSError):  # the thread may have ended meanwhile
                os.sched_setscheduler(native_id, policy, os.sched_param(priority))
        self._old_companion_policies = []
        self.companions_raised = 0
        if self._old_timer_slack_ns is not None:
            _set_timer_slack(self._old_timer_slack_ns)
            self._old_timer_slack_ns = None
        if self._old_switch_interval is not None:
            sys.setswitchinterval(self._old_switch_interval)
            self._old_switch_interval = None
        if self._heap_frozen:
            gc.unfreeze()
            self._heap_frozen = False
        if self._gc_managed:
            gc.unfreeze()
            if self._gc_was_enabled:
                gc.enable()
            self._gc_managed = False
        if self._old_affinity is not None and hasattr(os, "sched_setaffinity"):
            os.sched_setaffinity(0, self._old_affinity)
            self._old_affinity = None
            self.affinity_applied = False
        if self._old_policy is not None:
            policy, priority = self._old_policy
            try:
                os.sched_setscheduler(0, policy, os.sched_param(priority))
            except OSError:  # dropping priority is always allowed, but do not fail a shutdown on it
                log.warning("could not restore the scheduling policy")
            self._old_policy = None
            self.fifo_applied = False

    def _raise_companion(self, thread: threading.Thread, priority: int) -> None:
        native_id = thread.native_id
        if native_id is None or not thread.is_alive() or not hasattr(os, "sched_setscheduler"):
            log.info("companion thread %s not running; not raised", thread.name)
            return
        try:
            old = (os.sched_getscheduler(native_id), os.sched_getparam(native_id).sched_priority)
            os.sched_setscheduler(native_id, os.SCHED_FIFO, os.sched_param(priority))
        except OSError as exc:
            log.info("SCHED_FIFO for thread %s not permitted (%s); it keeps its priority",
                     thread.name, exc.strerror or exc)
            return
        self._old_companion_policies.append((native_id, *old))
        self.companions_raised += 1
        log.info("thread %s runs SCHED_FIFO at priority %d", thread.name, priority)

    def _set_fifo(self, priority: int) -> None:
        if not hasattr(os, "sched_setscheduler"):
            log.info("SCHED_FIFO not available on this system; the loop runs at normal priority")
            return
        try:
            old = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except (PermissionError, OSError) as exc:
            log.info("SCHED_FIFO priority %d not permitted (%s); the loop runs at normal priority",
                     priority, exc.strerror or exc)
            return
        self._old_policy = old
        self.fifo_applied = True
        log.info("loop thread runs SCHED_FIFO at priority %d", priority)

    def _set_affinity(self, cpus: set[int]) -> None:
        if not hasattr(os, "sched_setaffinity"):
            log.info("CPU affinity not available on this system; skipped")
            return
        try:
            old = os.sched_getaffinity(0)
            os.sched_setaffinity(0, cpus)
        except OSError as exc:
            log.info("CPU affinity %s not permitted (%s); skipped", sorted(cpus), exc.strerror or exc)
            return
        self._old_affinity = old
        self.affinity_applied = True
        log.info("loop thread pinned to CPU %s", sorted(cpus))


def notifier_threads(notifier: object) -> list[threading.Thread]:
    """The receive threads of a python-can `Notifier` (canopen's `Network.notifier`), to raise.

    python-can keeps them in the private `_readers` list (4.6); an empty list if that changes.
    """
    readers = getattr(notifier, "_readers", [])
    return [t for t in readers if isinstance(t, threading.Thread)]

