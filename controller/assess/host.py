"""Assessments on the running controller (ASSESS), hosted like the characterization tests.

ASSESS starts one in a worker thread on a ControllerDut; each tick the runtime asks `before_tick`
for the motor velocity set-point that replaces the chain's (the supervisor still clamps it and
trips on the measured torque and the range) and reports the tick with `after_tick`. A fault, a
stop or the session's end aborts it. No knee fixture is asked for: the patient sits in the orthosis
as for a session. The result is kept for STATUS and the `result` query; the backend stores it with
the patient.
"""

from __future__ import annotations

import contextlib
import functools
import threading
import time
from collections.abc import Callable
from typing import Any

from controller.assess.procedure import run_assessment
from controller.assess.protocol import AssessmentLimits, AssessmentSpec
from controller.contract.enums import AssessmentKind, TestState
from controller.control.chain import ControlChain, TickOutput
from controller.device.drive_io import DriveFeedback
from controller.errors import CommandRejected, GenuError
from controller.identify.chain_route import sample_of
from controller.identify.controller_dut import ControllerDut
from controller.identify.dut import MotorVelocity, run_for
from controller.identify.procedure_drive import ProcedureDrive, enable_when_allowed
from controller.identify.procedure_worker import ProcedureJob, ProcedureWorker
from controller.identify.progress import scaled


def _no_fixture(fixture: object) -> None:
    raise GenuError("an assessment needs no knee fixture")


class ControllerAssessment:
    """One assessment at a time on the running controller; see the module docstring."""

    def __init__(self, loop_rate_hz: float, *, wall_clock: Callable[[], float] = time.time) -> None:
        self._rate = loop_rate_hz
        self._wall = wall_clock
        self._lock = threading.Lock()
        self._kind: AssessmentKind | None = None
        self._state = TestState.IDLE
        self._progress = 0.0
        self._message = ""
        self._result: dict[str, Any] | None = None
        self._dut: ControllerDut | None = None
        self._thread: ProcedureJob | None = None
        # Started now, before the loop: Thread.start() on the loop thread would stall a tick.
        self._worker = ProcedureWorker("assessment")
        self._route = ProcedureDrive()

    @property
    def active(self) -> bool:
        return self._dut is not None

    def start(
        self,
        spec: AssessmentSpec,
        limits: AssessmentLimits,
        *,
        enable: Callable[[], None],
        disable: Callable[[], None],
        settle_s: float,
    ) -> None:
        if self._dut is not None:
            raise CommandRejected(f"kind={spec.kind.value}: an assessment is running", field="kind")
        dut = ControllerDut(self._rate, _no_fixture)
        with self._lock:
            self._kind, self._state = spec.kind, TestState.RUNNING
            self._progress, self._message = 0.0, "starting"
        self._dut = dut
        self._route.reset()
        self._thread = self._worker.submit(
            functools.partial(self._work, dut, spec, limits, enable, disable, settle_s)
        )

    def abort(self, reason: str) -> None:
        if self._dut is not None:
            self._dut.abort(reason)

    def result(self) -> dict[str, Any] | None:
        with self._lock:
            return dict(self._result) if self._result is not None else None

    # -- the loop thread ------------------------------------------------------------------------------

    def before_tick(self, chain: ControlChain) -> float | None:
        dut = self._dut
        if dut is None:
            return None
        return self._route.velocity_rad_per_s(dut, chain)

    def after_tick(
        self,
        out: TickOutput,
        feedback: DriveFeedback,
        sent_rad_per_s: float,
        fault: str | None,
        moving: bool,
    ) -> bool:
        dut = self._dut
        if dut is None:
            return False
        stopped = self._route.session_stopped(moving)
        if fault is not None:
            self.abort(fault)
        elif stopped:
            self.abort("the session stopped during the assessment")
        dut.publish(sample_of(out, feedback, sent_rad_per_s, None))
        thread = self._thread
        if thread is None or thread.is_alive() or moving:
            return False
        thread.join()
        self._dut, self._thread = None, None
        return True

    def status(self) -> dict[str, Any]:
        with self._lock:
            return {
                "kind": self._kind.value if self._kind is not None else "",
                "state": self._state.value,
                "progress": self._progress,
                "message": self._message,
                "has_result": self._result is not None,
            }

    # -- the worker thread ----------------------------------------------------------------------------

    def _report(self, fraction: float, message: str) -> None:
        with self._lock:
            self._progress = max(0.0, min(1.0, fraction))
            self._message = message

    def _work(
        self,
        dut: ControllerDut,
        spec: AssessmentSpec,
        limits: AssessmentLimits,
        enable: Callable[[], None],
        disable: Callable[[], None],
        settle_s: float,
    ) -> None:
        name = spec.kind.value
        try:
            dut.apply(MotorVelocity(0.0))
            enable_when_allowed(dut, enable, self._rate)
            self._report(0.0, f"{name}: waiting {settle_s:.1f} s for the enable ramp")
            run_for(dut, settle_s)
            payload = run_assessment(dut, spec, limits, scaled(self._report, 0.0, 0.99))
            payload["finished_unix_s"] = self._wall()
            with self._lock:
                self._result = payload
                self._state, self._progress = TestState.SUCCEEDED, 1.0
                self._message = f"{name}: done"
        except GenuError as exc:
            with self._lock:
                self._state, self._message = TestState.FAILED, f"{name}: {exc}"
        finally:
            with contextlib.suppress(GenuError):
                dut.apply(MotorVelocity(0.0))
            disable()
