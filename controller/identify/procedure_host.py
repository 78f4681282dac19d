"""One procedure at a time on the running controller: what CALIBRATE, START_TEST and ASSESS share.

A host runs its procedure in a worker thread on a `ControllerDut`. On the loop thread the runtime
asks `before_tick` what drives the motor and reports each tick with `after_tick`; a fault or a stop
of the session aborts the procedure, and the host is free again once the worker has ended and the
drive has stopped. The subclasses add the procedure, its result and its STATUS.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from controller.control.chain import ControlChain, TickOutput
from controller.device.drive_io import DriveFeedback
from controller.identify.chain_route import sample_of
from controller.identify.controller_dut import ControllerDut
from controller.identify.procedure_drive import ProcedureDrive
from controller.identify.procedure_worker import ProcedureJob, ProcedureWorker


class ProcedureHost:
    """The loop-thread and worker-thread bookkeeping of one procedure; see the module docstring."""

    def __init__(
        self,
        loop_rate_hz: float,
        *,
        name: str,
        what: str,
        reference_torque: Callable[[], float] | None = None,
    ) -> None:
        self._rate = loop_rate_hz
        self._what = what  # "calibration", "test", "assessment": in the reason of an abort
        self._reference = reference_torque
        self._lock = threading.Lock()
        self._progress = 0.0
        self._message = ""
        self._dut: ControllerDut | None = None
        self._thread: ProcedureJob | None = None
        # Started now, before the loop: Thread.start() on the loop thread would stall a tick.
        self._worker = ProcedureWorker(name)
        self._route = ProcedureDrive()

    @property
    def active(self) -> bool:
        """A procedure runs, or has ended and the drive has not stopped yet."""
        return self._dut is not None

    def _launch(self, dut: ControllerDut, work: Callable[[], None]) -> None:
        """From the loop thread: run `work` on the worker with `dut` as the procedure's device."""
        self._dut = dut
        self._route.reset()
        self._thread = self._worker.submit(work)

    def abort(self, reason: str) -> None:
        if self._dut is not None:
            self._dut.abort(reason)
            self._aborted(reason)

    def _aborted(self, reason: str) -> None:
        """What a subclass also ends on an abort (a pending fixture confirmation)."""

    # -- the loop thread ------------------------------------------------------------------------------

    def before_tick(self, chain: ControlChain) -> float | None:
        """The velocity set-point [rad/s] that replaces the chain's this tick, or None if the chain drives."""
        dut = self._dut
        if dut is None:
            return None
        return self._route.velocity_rad_per_s(dut, chain)

    def _tick_ends_procedure(
        self,
        out: TickOutput,
        feedback: DriveFeedback,
        sent_rad_per_s: float,
        fault: str | None,
        moving: bool,
    ) -> bool:
        """Report the tick to the procedure; True once, when it has ended and the drive stopped."""
        dut = self._dut
        if dut is None:
            return False
        stopped = self._route.session_stopped(moving)
        if fault is not None:
            self.abort(fault)
        elif stopped:
            self.abort(f"the session stopped during the {self._what}")
        reference = self._reference() if self._reference is not None else None
        dut.publish(sample_of(out, feedback, sent_rad_per_s, reference))
        thread = self._thread
        if thread is None or thread.is_alive() or moving:
            return False
        thread.join()
        self._dut, self._thread = None, None
        return True

    # -- the worker thread ----------------------------------------------------------------------------

    def _report(self, fraction: float, message: str) -> None:
        with self._lock:
            self._progress = max(0.0, min(1.0, fraction))
            self._message = message
