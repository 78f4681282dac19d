"""One emergency stop is one fault record and one log line (issue 4).

The link calls the controller's `emergency_stop` at once from its estop thread (`on_estop`, as
controller/app.py wires it) and then hands the same stop to the command handler as ESTOP, so that
the state machine records it even without the callback. Both used to queue it in the supervisor:
every press latched two emergency-stop records and logged "fault emergency_stop: ..." twice. The
link now marks the handed-over ESTOP `applied` when its callback ran.
"""

from __future__ import annotations

import logging
import time

import pytest

from controller.link.messages import CommandKind
from controller.safety.faults import FaultCode
from tests.controller.safety.test_enable_design_gate import Rig, rig


def _estop_records(r: Rig) -> int:
    return sum(1 for f in r.runtime.supervisor.fault_log if f.code is FaultCode.EMERGENCY_STOP)


def _wait_for_records(r: Rig, n: int) -> None:
    end = time.monotonic() + 5.0
    while _estop_records(r) < n and time.monotonic() < end:
        time.sleep(0.01)
    time.sleep(0.1)  # a second record, were there one, would latch within a tick or two


@pytest.mark.parametrize("wired", [True, False], ids=["on_estop wired", "no callback"])
def test_each_press_is_recorded_and_logged_once(wired: bool, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.WARNING, logger="controller.runtime")
    with rig(200.0) as r:
        link = r.runtime.link
        if wired:
            link.on_estop = r.runtime.emergency_stop  # type: ignore[attr-defined]
        reply = r.command(CommandKind.ESTOP, {"reason": "stop button"})  # the command socket
        assert reply.ok, reply.reason
        _wait_for_records(r, 1)
        assert _estop_records(r) == 1
        assert r.command(CommandKind.STATUS).data["safety_state"] == "stopped_fault"
        assert r.command(CommandKind.RESET_FAULT).ok
        assert r.client.estop("stop key").ok  # the estop socket: callback now, handler next tick
        _wait_for_records(r, 2)
        assert _estop_records(r) == 2
        assert r.command(CommandKind.STATUS).data["fault"] == "emergency_stop"
    messages = [rec.getMessage() for rec in caplog.records]
    lines = [m for m in messages if m.startswith("fault emergency_stop")]
    assert len(lines) == 2, lines
    assert "stop button" in lines[0] and "stop key" in lines[1]


def test_a_stop_recorded_long_ago_does_not_hide_a_new_one() -> None:
    with rig(200.0) as r:
        # A direct call (no link hand-over follows), a reset, then the same reason on the link:
        # the handler must record it.
        r.runtime.emergency_stop("same words")
        _wait_for_records(r, 1)
        assert r.command(CommandKind.RESET_FAULT).ok
        assert r.command(CommandKind.ESTOP, {"reason": "same words"}).ok
        _wait_for_records(r, 2)
        assert _estop_records(r) == 2
        assert r.command(CommandKind.STATUS).data["safety_state"] == "stopped_fault"
