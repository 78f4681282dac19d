"""A procedure run inside a paused therapy session sets the chain's mode for its own commands; the
session resumes in its own mode, never in the procedure's last torque step (in-process rig of the
design-gate tests, on the simulated EPOS)."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from controller.link.messages import CommandKind
from tests.controller.safety.test_enable_design_gate import Rig, rig


@contextmanager
def _console(r: Rig) -> Iterator[None]:
    """The console's heartbeat, as the live screen sends it while a procedure runs."""
    stop = threading.Event()

    def beat() -> None:
        while not stop.wait(0.1):
            r.client.request(CommandKind.HEARTBEAT, {"source": "console"}, timeout_s=2.0)

    thread = threading.Thread(target=beat, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


def _until(r: Rig, what: str, check: Any, timeout_s: float = 20.0) -> dict[str, Any]:
    end = time.monotonic() + timeout_s
    while True:
        status: dict[str, Any] = r.command(CommandKind.STATUS).data
        if check(status):
            return status
        assert time.monotonic() < end, f"{what}: not within {timeout_s} s; STATUS {status}"
        time.sleep(0.05)


def test_a_session_resumes_in_its_own_mode_after_a_procedure_ran_in_it() -> None:
    session_mode = {"mode": "variable_impedance", "gait_timing": "online"}
    with rig(200.0) as r, _console(r):
        assert r.command(CommandKind.SET_MODE, session_mode).ok
        started = r.command(CommandKind.START_TEST, {"test": "motor_impedance"})
        assert started.ok, started.reason
        # The test commands zero torque through the chain: torque tracking on the reference's clock.
        taken = _until(r, "the test's own mode", lambda s: s["mode"] == "torque_tracking")
        assert taken["gait_timing"] == "trajectory"
        r.command(CommandKind.STOP)
        _until(r, "the test ended", lambda s: s["characterization"]["state"] != "running")
        resumed = r.enable()
        assert resumed.ok, resumed.reason
        assert (resumed.data["mode"], resumed.data["gait_timing"]) == ("variable_impedance", "online")
        assert r.command(CommandKind.DISABLE).ok
        # Once put back, the therapist's own change stands: a later ENABLE keeps it.
        assert r.command(CommandKind.SET_MODE, {"mode": "transparent"}).ok
        again = r.enable()
        assert again.ok and again.data["mode"] == "transparent", again.reason
