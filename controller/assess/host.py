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
import time
from collections.abc import Callable
from typing import Any

from controller.assess.procedure import run_assessment
from controller.assess.protocol import AssessmentLimits, AssessmentSpec
from controller.contract.enums import AssessmentKind, TestState
from controller.control.chain import TickOutput
from controller.device.drive_io import DriveFeedback
from controller.errors import CommandRejected, GenuError
from controller.identify.controller_dut import ControllerDut
from controller.identify.dut import MotorVelocity, run_for
from controller.identify.procedure_drive import enable_when_allowed
from controller.identify.procedure_host import ProcedureHost
from controller.identify.progress import scaled


def _no_fixture(fixture: object) -> None:
    raise GenuError("an assessment needs no knee fixture")


class ControllerAssessment(ProcedureHost):
    """One assessment at a time on the running controller; see the module docstring."""

    def __init__(self, loop_rate_hz: float, *, wall_clock: Callable[[], float] = time.time) -> None:
        super().__init__(loop_rate_hz, name="assessment", what="assessment")
        self._wall = wall_clock
        self._kind: AssessmentKind | None = None
        self._state = TestState.IDLE
        self._result: dict[str, Any] | None = None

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
        self._launch(dut, functools.partial(self._work, dut, spec, limits, enable, disable, settle_s))

    def result(self) -> dict[str, Any] | None:
        with self._lock:
            return dict(self._result) if self._result is not None else None

    # -- the loop thread ------------------------------------------------------------------------------

    def after_tick(
        self,
        out: TickOutput,
        feedback: DriveFeedback,
        sent_rad_per_s: float,
        fault: str | None,
        moving: bool,
    ) -> bool:
        """Report the tick; True once, when the assessment has ended and the drive stopped."""
        return self._tick_ends_procedure(out, feedback, sent_rad_per_s, fault, moving)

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
