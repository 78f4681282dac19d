"""Backlash centring and spring calibration on the running controller (CEP 2015 sec. 3.1).

`ControllerCalibration` is the runtime's side: CALIBRATE starts a procedure in a worker thread on a
`ControllerDut`; each tick the runtime asks `before_tick` what drives the motor (the procedure's
command routed to the chain, or a direct velocity set-point that the supervisor still clamps) and
reports the tick with `after_tick`. A fault or a stop of the session aborts the procedure. On success
the worker stores the new SpringCalibration (file I/O stays off the loop thread) and the loop thread
loads it into the chain's TorqueSensing once the drive has stopped.

Without a reference torque sensor the stiffness cannot be measured: `backlash` recentres the play and
keeps the stored (or published) stiffness, `spring` is refused.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import logging
from collections.abc import Callable
from enum import StrEnum
from pathlib import Path
from typing import Any

from controller.control.chain import TickOutput
from controller.control.sensing import SpringCalibration
from controller.device.drive_io import DriveFeedback
from controller.errors import CommandRejected, GenuError
from controller.identify.backlash import centre_backlash
from controller.identify.controller_dut import ControllerDut, FixtureConfirmation, fixture_name
from controller.identify.dut import KneeFixture, MotorVelocity
from controller.identify.procedure_drive import enable_when_allowed
from controller.identify.procedure_host import ProcedureHost
from controller.identify.progress import scaled
from controller.identify.spring_calibration import SpringCalibrationSpec, calibrate_spring

_log = logging.getLogger(__name__)


class CalibrationProcedure(StrEnum):
    BACKLASH = "backlash"  # recentre the motor in the play, keep the stiffness
    SPRING = "spring"  # backlash, then stiffness against the reference torque sensor


class CalibrationState(StrEnum):
    IDLE = "idle"
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"


class ControllerCalibration(ProcedureHost):
    """One calibration at a time on the running controller; see the module docstring."""

    def __init__(
        self,
        loop_rate_hz: float,
        *,
        reference_torque: Callable[[], float] | None = None,
        fixture_setter: Callable[[KneeFixture], None] | None = None,
    ) -> None:
        super().__init__(
            loop_rate_hz, name="calibration", what="calibration", reference_torque=reference_torque
        )
        self._confirmation = FixtureConfirmation()
        self._fixture_setter = fixture_setter or self._confirmation
        self._procedure: CalibrationProcedure | None = None
        self._state = CalibrationState.IDLE
        self._result: SpringCalibration | None = None

    def start(
        self,
        procedure: CalibrationProcedure,
        current: SpringCalibration,
        *,
        enable: Callable[[], None],
        disable: Callable[[], None],
        store: Callable[[SpringCalibration], Path],
        spec: SpringCalibrationSpec | None = None,
    ) -> None:
        """Start `procedure` in a worker thread (called from the loop thread); `spec` sets the
        spring procedure's steps and dwell (the paper's 0.14 deg, 10 s by default)."""
        if self._dut is not None:
            raise CommandRejected(
                f"procedure={procedure.value}: a {self._procedure} calibration is running", field="procedure"
            )
        if procedure is CalibrationProcedure.SPRING and self._reference is None:
            raise CommandRejected(
                "procedure=spring: the stiffness is measured against a reference torque sensor "
                "(CEP 2015 sec. 3.1) and none is configured; procedure=backlash recentres the play "
                "and keeps the stored stiffness",
                field="procedure",
            )
        has_reference = self._reference is not None
        dut = ControllerDut(self._rate, self._fixture_setter, has_reference_torque=has_reference)
        with self._lock:
            self._procedure, self._state = procedure, CalibrationState.RUNNING
            self._progress, self._message, self._result = 0.0, "starting", None
        self._confirmation.reset()
        self._launch(
            dut, functools.partial(self._work, dut, procedure, current, enable, disable, store, spec)
        )

    def confirm_fixture(self) -> bool:
        return self._confirmation.confirm()

    def _aborted(self, reason: str) -> None:
        self._confirmation.cancel(reason)

    # -- the loop thread ------------------------------------------------------------------------------

    def after_tick(
        self,
        out: TickOutput,
        feedback: DriveFeedback,
        sent_rad_per_s: float,
        fault: str | None,
        moving: bool,
    ) -> SpringCalibration | None:
        """Report the tick; returns the new calibration once, when it succeeded and the drive stopped."""
        if not self._tick_ends_procedure(out, feedback, sent_rad_per_s, fault, moving):
            return None
        with self._lock:
            if self._result is not None:
                self._state, self._progress = CalibrationState.SUCCEEDED, 1.0
            return self._result

    def status(self) -> dict[str, Any]:
        with self._lock:
            pending = self._confirmation.pending
            return {
                "procedure": self._procedure.value if self._procedure is not None else "",
                "progress": self._progress,
                "message": self._message,
                "state": self._state.value,
                "fixture": fixture_name(pending) if pending is not None else "",
            }

    # -- the worker thread ----------------------------------------------------------------------------

    def _work(
        self,
        dut: ControllerDut,
        procedure: CalibrationProcedure,
        current: SpringCalibration,
        enable: Callable[[], None],
        disable: Callable[[], None],
        store: Callable[[SpringCalibration], Path],
        spec: SpringCalibrationSpec | None,
    ) -> None:
        try:
            enable_when_allowed(dut, enable, self._rate)
            if procedure is CalibrationProcedure.BACKLASH:
                b = centre_backlash(dut, progress=scaled(self._report, 0.0, 0.95))
                calibration = dataclasses.replace(
                    current,
                    backlash_rad=b.backlash_rad,
                    motor_offset_counts=b.centre_motor_counts,
                    output_offset_counts=b.output_counts_at_centre,
                )
            else:
                b = centre_backlash(dut, progress=scaled(self._report, 0.0, 0.3))
                calibration = calibrate_spring(
                    dut,
                    spec,
                    motor_offset_counts=b.centre_motor_counts,
                    output_offset_counts=b.output_counts_at_centre,
                    progress=scaled(self._report, 0.3, 0.95),
                ).calibration
            path = store(calibration)
            # The file's place is the engineer's (the log); the console's message leaves it out.
            _log.info("%s calibration stored in %s", procedure.value, path)
            with self._lock:
                # SUCCEEDED once the loop thread has loaded it (after_tick), so STATUS never says
                # succeeded while the old calibration is still in use.
                self._result, self._progress = calibration, 0.99
                self._message = (
                    f"{procedure.value}: backlash ± {calibration.backlash_rad:.4f} rad, motor centre "
                    f"{calibration.motor_offset_counts} counts, spring stiffness "
                    f"{calibration.stiffness_extension_nm_per_rad:.1f} N·m/rad in extension, "
                    f"{calibration.stiffness_compression_nm_per_rad:.1f} N·m/rad in compression;"
                    " stored on the controller"
                )
        except (GenuError, OSError) as exc:
            with self._lock:
                self._state, self._message = CalibrationState.FAILED, f"{procedure.value}: {exc}"
        finally:
            with contextlib.suppress(GenuError):  # aborted: the loop sends 0 rpm anyway
                dut.apply(MotorVelocity(0.0))
            disable()
