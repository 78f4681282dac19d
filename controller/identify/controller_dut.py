"""The device under test on the running controller: a procedure in a worker thread, the loop ticking.

The loop thread owns the chain and the drive. Each tick it takes the procedure's command
(`ControllerDut.command`), routes it to the chain or to the direct velocity path, lets the safety
supervisor clamp what is sent, and hands the tick's sample back (`publish`). The procedure thread
calls `apply()` (the command for the coming ticks), `step()` (wait for the next tick, on a
threading.Condition) and `read()` (that tick's sample). A fault, a stop or a lost loop ends the wait
with a CalibrationError, which aborts the procedure.

The knee fixture (clamped, free, moved) is asked of the clinician through the progress message and
`FixtureConfirmation` waits until it is confirmed over the link. On the simulator the backend
confirms after setting the simulated patient (`fixture_behaviour`, or for an imposed motion
SimControlClient.impose_motion with the fixture's motion), so both run the same code.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable

from controller.contract.enums import FIXTURE_PATIENT, KneeFixtureName
from controller.errors import CalibrationError, ConfigurationError
from controller.identify.dut import (
    DutCommand,
    DutSample,
    FreeKnee,
    HeldKnee,
    ImposedKneeMotion,
    KneeFixture,
    MotorVelocity,
)
from controller.modes import PatientBehaviour

#: A tick missing this long means the loop is not running: the procedure stops waiting.
DEFAULT_TICK_TIMEOUT_S = 1.0


def fixture_name(fixture: KneeFixture) -> KneeFixtureName:
    if isinstance(fixture, HeldKnee):
        return KneeFixtureName.HELD
    if isinstance(fixture, FreeKnee):
        return KneeFixtureName.FREE
    return KneeFixtureName.IMPOSED_MOTION


def fixture_behaviour(fixture: KneeFixture) -> PatientBehaviour:
    """The simulated patient that provides a fixture (controller/contract/enums.py FIXTURE_PATIENT)."""
    behaviour = FIXTURE_PATIENT.get(fixture_name(fixture))
    if behaviour is not None:
        return behaviour
    raise ConfigurationError(
        f"fixture {fixture_name(fixture)}: not a patient behaviour; the simulator imposes the "
        "fixture's motion itself (SimControlClient.impose_motion)"
    )


class FixtureConfirmation:
    """A fixture setter that asks for the fixture and waits until it is confirmed (or cancelled)."""

    def __init__(self, timeout_s: float = 600.0) -> None:
        if not (math.isfinite(timeout_s) and timeout_s > 0.0):
            raise ConfigurationError(f"timeout_s={timeout_s}: must be finite and > 0")
        self._timeout_s = timeout_s
        self._cond = threading.Condition()
        self._pending: KneeFixture | None = None
        self._confirmed = False
        self._cancelled: str | None = None

    @property
    def pending(self) -> KneeFixture | None:
        with self._cond:
            return self._pending

    def __call__(self, fixture: KneeFixture) -> None:
        with self._cond:
            self._pending, self._confirmed = fixture, False
            ok = self._cond.wait_for(lambda: self._confirmed or self._cancelled is not None, self._timeout_s)
            self._pending = None
            if self._cancelled is not None:
                raise CalibrationError(self._cancelled)
            if not ok:
                raise CalibrationError(
                    f"knee fixture '{fixture_name(fixture)}' not confirmed within {self._timeout_s:.0f} s"
                )

    def confirm(self) -> bool:
        """True when a fixture was waiting for confirmation."""
        with self._cond:
            if self._pending is None:
                return False
            self._confirmed = True
            self._cond.notify_all()
            return True

    def reset(self) -> None:
        """Ready for a new procedure: forget an earlier cancellation."""
        with self._cond:
            self._pending, self._confirmed, self._cancelled = None, False, None

    def cancel(self, reason: str) -> None:
        with self._cond:
            self._cancelled = reason
            self._cond.notify_all()


class ControllerDut:
    """DeviceUnderTest whose ticks are the running controller's; see the module docstring."""

    def __init__(
        self,
        loop_rate_hz: float,
        fixture_setter: Callable[[KneeFixture], None],
        *,
        has_reference_torque: bool = False,
        tick_timeout_s: float = DEFAULT_TICK_TIMEOUT_S,
    ) -> None:
        if not (math.isfinite(loop_rate_hz) and loop_rate_hz > 0.0):
            raise ConfigurationError(f"loop_rate_hz={loop_rate_hz}: must be finite and > 0")
        self._rate = loop_rate_hz
        self._fixture_setter = fixture_setter
        self._has_reference = has_reference_torque
        self._timeout_s = tick_timeout_s
        self._cond = threading.Condition()
        self._command: DutCommand = MotorVelocity(0.0)
        self._sample: DutSample | None = None
        self._ticks = 0
        self._abort: str | None = None

    # -- the procedure's side (worker thread) ------------------------------------------------------

    @property
    def loop_rate_hz(self) -> float:
        return self._rate

    @property
    def has_reference_torque(self) -> bool:
        return self._has_reference

    def set_fixture(self, fixture: KneeFixture) -> None:
        self._raise_if_aborted()
        if isinstance(fixture, ImposedKneeMotion) and not self._has_reference:
            # An imposed motion needs a rig; the procedures that use it need the reference too.
            raise CalibrationError("an imposed knee motion needs a test rig with a torque sensor")
        self._fixture_setter(fixture)
        self._raise_if_aborted()

    def apply(self, command: DutCommand) -> None:
        with self._cond:
            self._raise_if_aborted_locked()
            self._command = command

    def step(self) -> None:
        with self._cond:
            seen = self._ticks
            ok = self._cond.wait_for(lambda: self._ticks > seen or self._abort is not None, self._timeout_s)
            self._raise_if_aborted_locked()
            if not ok:
                raise CalibrationError(f"the control loop did not tick within {self._timeout_s} s")

    def read(self) -> DutSample:
        with self._cond:
            if self._sample is None:
                raise CalibrationError("no tick has been seen yet: step() first")
            return self._sample

    # -- the loop's side ----------------------------------------------------------------------------

    @property
    def command(self) -> DutCommand:
        with self._cond:
            return self._command

    def publish(self, sample: DutSample) -> None:
        """The tick's sample; wakes the procedure."""
        with self._cond:
            self._sample = sample
            self._ticks += 1
            self._cond.notify_all()

    def abort(self, reason: str) -> None:
        """End the procedure: its next call raises CalibrationError(reason)."""
        with self._cond:
            if self._abort is None:
                self._abort = reason
            self._cond.notify_all()

    @property
    def aborted(self) -> str | None:
        with self._cond:
            return self._abort

    def _raise_if_aborted(self) -> None:
        with self._cond:
            self._raise_if_aborted_locked()

    def _raise_if_aborted_locked(self) -> None:
        if self._abort is not None:
            raise CalibrationError(self._abort)
