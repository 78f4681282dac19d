"""The loop-thread side of a procedure on the running controller (procedure_host.py): routing the
procedure's command through the chain, noticing a stopped session, and enabling from the worker
once the supervisor allows it."""

from __future__ import annotations

from collections.abc import Callable

from controller.control.chain import ControlChain
from controller.device.drive_io import RigDrive
from controller.errors import CommandRejected, GenuError
from controller.identify.chain_route import route_command
from controller.identify.controller_dut import ControllerDut
from controller.identify.dut import DutCommand, MotorVelocity

#: How long the worker keeps asking the supervisor to enable (it must first see the procedure run).
ENABLE_WAIT_S = 2.0


class ProcedureDrive:
    """Loop-thread state of one procedure: the command last routed and what drives the motor."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._previous: DutCommand = MotorVelocity(0.0)
        self._drive = RigDrive.VELOCITY
        self._override_rad_per_s = 0.0
        self._was_moving = False

    def velocity_rad_per_s(self, dut: ControllerDut, chain: ControlChain) -> float | None:
        """The velocity set-point [rad/s] that replaces the chain's this tick, or None if the chain drives."""
        if dut.aborted is not None:
            return 0.0
        command = dut.command
        if command != self._previous:
            try:
                self._drive, self._override_rad_per_s = route_command(chain, command, self._previous)
            except GenuError as exc:
                dut.abort(f"command refused: {exc}")
                self._drive, self._override_rad_per_s = RigDrive.VELOCITY, 0.0
            self._previous = command
        if self._drive is RigDrive.CHAIN:
            return None
        return self._override_rad_per_s if self._drive is RigDrive.VELOCITY else 0.0

    def session_stopped(self, moving: bool) -> bool:
        """True on the tick the drive stops moving after it moved (a stop during the procedure)."""
        stopped = self._was_moving and not moving
        self._was_moving = moving
        return stopped


def enable_when_allowed(dut: ControllerDut, enable: Callable[[], None], loop_rate_hz: float) -> None:
    """From the worker: ask the supervisor to enable, tick by tick, until it accepts."""
    last: CommandRejected | None = None
    for _ in range(max(1, round(ENABLE_WAIT_S * loop_rate_hz))):
        dut.step()
        try:
            enable()
            return
        except CommandRejected as exc:  # the supervisor leaves INHIBITED one tick after start
            last = exc
    raise last if last is not None else CommandRejected("enable: not allowed", field="enable")
