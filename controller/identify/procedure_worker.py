"""A thread started before the control loop that runs the procedures the loop thread hands it.

CALIBRATE and START_TEST are handled on the loop thread. Starting a thread there costs far more
than creating it: `Thread.start()` waits until the new thread runs, and a new thread that goes
straight on running Python (a procedure does) keeps the GIL for the interpreter's switch interval,
5 ms: the loop thread stood still for a whole 200 Hz tick (measured 5.2 ms median with a busy
target, 0.2 ms with an idle one). Handing a job to a thread that already waits costs a queue put.
"""

from __future__ import annotations

import logging
import queue
import threading
import weakref
from collections.abc import Callable

log = logging.getLogger(__name__)


class ProcedureJob:
    """One job handed to a ProcedureWorker; `is_alive` / `join` as for the thread it replaces."""

    __slots__ = ("_done", "_run")

    def __init__(self, run: Callable[[], None]) -> None:
        self._run = run
        self._done = threading.Event()

    def is_alive(self) -> bool:
        """True until the job has run (queued or running)."""
        return not self._done.is_set()

    def join(self, timeout: float | None = None) -> None:
        self._done.wait(timeout)


def _serve(jobs: queue.SimpleQueue[ProcedureJob | None]) -> None:
    while (job := jobs.get()) is not None:
        try:
            job._run()
        except Exception:  # a procedure reports its own errors; anything else must not kill the worker
            log.exception("procedure failed")
        finally:
            job._done.set()


class ProcedureWorker:
    """One daemon thread, started here (build it before the loop starts), running jobs in order.

    The thread ends when the worker is garbage collected (or `close()` is called).
    """

    def __init__(self, name: str) -> None:
        self._jobs: queue.SimpleQueue[ProcedureJob | None] = queue.SimpleQueue()
        self.thread = threading.Thread(target=_serve, args=(self._jobs,), name=name, daemon=True)
        self.thread.start()
        self._finalizer = weakref.finalize(self, self._jobs.put, None)

    def submit(self, run: Callable[[], None]) -> ProcedureJob:
        """Queue `run` for the worker thread; returns at once (safe from any thread)."""
        job = ProcedureJob(run)
        self._jobs.put(job)
        return job

    def close(self) -> None:
        """Let the thread end once the queued jobs have run."""
        self._finalizer()
