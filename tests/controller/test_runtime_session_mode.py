"""A procedure run inside a paused therapy session sets the chain's mode for its own commands; the
session resumes in its own mode, never in the procedure's last torque step (in-process rig of the
design-gate tests, on the simulated EPOS)."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import pytest

from controller.link.messages import CommandKind
from tests.controller.safety.test_enable_design_gate import Rig, rig

#: Procedures enable the drive on the real clock, watched by the console's heartbeat from a thread:
#: beside the unit tests on a loaded machine the watchdog tripped (console_lost); alone, after them.
pytestmark = pytest.mark.serial


@contextmanager
def _console(r: Rig, first_after_s: float = 0.0) -> Iterator[None]:
    """The console's heartbeat, as the live screen sends it while a procedure runs."""
    stop = threading.Event()

    def beat() -> None:
        if stop.wait(first_after_s):
            return
        while True:
            r.client.request(CommandKind.HEARTBEAT, {"source": "console"}, timeout_s=2.0)
            if stop.wait(0.1):
                return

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


#: A fixed-impedance session's SET_MODE.
FIXED_40 = {"mode": "fixed_impedance", "stiffness_nm_per_rad": 40.0, "damping_nm_s_per_rad": 1.0}


def _test_taken_then_stopped(r: Rig) -> dict[str, Any]:
    """A characterization test started and stopped part-way; STATUS while it held the chain."""
    started = r.command(CommandKind.START_TEST, {"test": "motor_impedance"})
    assert started.ok, started.reason
    # The test commands zero torque through the chain: torque tracking on the reference's clock.
    taken = _until(r, "the test's own mode", lambda s: s["mode"] == "torque_tracking")
    r.command(CommandKind.STOP)
    # It holds the chain until its worker has ended and the drive stopped, a tick or more after its
    # state leaves running.
    _until(r, "the test ended", lambda _: not r.runtime.characterization.active)
    return taken


def test_a_session_resumes_in_its_own_mode_after_a_procedure_ran_in_it() -> None:
    session_mode = {"mode": "variable_impedance", "gait_timing": "online"}
    with rig(200.0) as r, _console(r):
        assert r.command(CommandKind.SET_MODE, session_mode).ok
        assert _test_taken_then_stopped(r)["gait_timing"] == "trajectory"
        resumed = r.enable()
        assert resumed.ok, resumed.reason
        assert (resumed.data["mode"], resumed.data["gait_timing"]) == ("variable_impedance", "online")
        assert r.command(CommandKind.DISABLE).ok
        # Once put back, the therapist's own change stands: a later ENABLE keeps it.
        assert r.command(CommandKind.SET_MODE, {"mode": "transparent"}).ok
        again = r.enable()
        assert again.ok and again.data["mode"] == "transparent", again.reason


def test_a_live_impedance_change_is_the_mode_the_session_resumes_in() -> None:
    with rig(200.0) as r, _console(r):
        assert r.command(CommandKind.SET_MODE, FIXED_40).ok
        changed = r.command(
            CommandKind.SET_IMPEDANCE, {"stiffness_nm_per_rad": 10.0, "damping_nm_s_per_rad": 0.5}
        )
        assert changed.ok, changed.reason
        _test_taken_then_stopped(r)
        resumed = r.enable()
        assert resumed.ok and resumed.data["mode"] == "fixed_impedance", resumed.reason
        time.sleep(0.2)  # ticks in the resumed mode
        last = r.runtime.last_output
        assert last is not None
        assert (last.stiffness_nm_per_rad, last.damping_nm_s_per_rad) == (10.0, 0.5)


def test_after_a_procedure_or_a_close_the_device_screens_enable_renders_no_torque() -> None:
    with rig(200.0) as r, _console(r):
        # A session's own mode does not outlive it.
        assert r.command(CommandKind.SET_MODE, FIXED_40).ok
        closed = r.command(CommandKind.CLOSE_SESSION, {"session": "rig"})
        assert closed.ok and closed.data["mode"] == "transparent", closed.data["mode"]
        # The device screen's session sets no mode: a test stopped part-way leaves its torque step
        # in the chain, and the next ENABLE must not render it.
        assert r.command(CommandKind.OPEN_SESSION, {"session": "device", "account": "tests"}).ok
        _test_taken_then_stopped(r)
        enabled = r.enable()
        assert enabled.ok and enabled.data["mode"] == "transparent", enabled.data["mode"]


def test_limits_only_narrow_under_a_motion_and_never_change_under_a_procedure() -> None:
    narrower = {"torque_limit_nm": 5.0}
    with rig(200.0) as r, _console(r):
        assert r.command(CommandKind.SET_MODE, {"mode": "transparent"}).ok
        assert r.enable().ok
        assert r.command(CommandKind.SET_LIMITS, narrower).ok  # a trip may follow, never a wider reach
        wider = r.command(CommandKind.SET_LIMITS, {})  # back to the configured limits
        assert not wider.ok and wider.data["field"] == "torque_limit_nm", wider.reason
        assert "while the device moves" in wider.reason
        assert r.command(CommandKind.DISABLE).ok
        _until(r, "stopped", lambda s: not s["enabled"])
        assert r.command(CommandKind.SET_LIMITS, {}).ok  # between motions
        assert r.command(CommandKind.CALIBRATE, {"procedure": "backlash"}).ok
        impedance = {"stiffness_nm_per_rad": 10.0, "damping_nm_s_per_rad": 0.0}
        for kind, args in ((CommandKind.SET_LIMITS, narrower), (CommandKind.SET_IMPEDANCE, impedance)):
            refused = r.command(kind, args)
            assert not refused.ok and "refused while" in refused.reason, (kind, refused.reason)
        r.command(CommandKind.DISABLE)  # ends the calibration


def test_a_close_during_the_stop_ramp_ends_it_in_its_mode_and_leaves_no_mode_behind() -> None:
    with rig(200.0) as r, _console(r):
        assert r.command(CommandKind.SET_MODE, FIXED_40).ok
        assert r.enable().ok
        _until(r, "moving", lambda s: s["safety_state"] == "active")
        closed = r.command(CommandKind.CLOSE_SESSION, {"session": "rig"})
        # The close's stop ramps down in the session's mode (switching mid-ramp cut it short).
        # (The supervisor takes the stop at its next check.)
        assert closed.ok and closed.data["safety_state"] in ("active", "stopping"), closed.data[
            "safety_state"
        ]
        assert closed.data["mode"] == "fixed_impedance"
        _until(r, "stopped", lambda s: s["safety_state"] != "stopping")
        assert r.command(CommandKind.OPEN_SESSION, {"session": "device", "account": "tests"}).ok
        enabled = r.enable()
        assert enabled.ok and enabled.data["mode"] == "transparent", enabled.data["mode"]


def test_a_live_impedance_change_after_a_procedure_waits_for_the_sessions_own_mode() -> None:
    change = {"stiffness_nm_per_rad": 10.0, "damping_nm_s_per_rad": 0.5}
    with rig(200.0) as r, _console(r):
        # A variable-impedance session has no impedance to change, whatever the procedure left.
        assert r.command(CommandKind.SET_MODE, {"mode": "variable_impedance"}).ok
        _test_taken_then_stopped(r)
        refused = r.command(CommandKind.SET_IMPEDANCE, change)
        assert not refused.ok and refused.data["field"] == "mode", refused.reason
        assert "variable_impedance" in refused.reason
        # A fixed-impedance session's change is kept for its ENABLE, not refused by the test's mode.
        assert r.command(CommandKind.SET_MODE, FIXED_40).ok
        _test_taken_then_stopped(r)
        kept = r.command(CommandKind.SET_IMPEDANCE, change)
        assert kept.ok and kept.data["mode"] == "torque_tracking", kept.reason
        assert r.enable().ok
        time.sleep(0.2)
        last = r.runtime.last_output
        assert last is not None and (last.stiffness_nm_per_rad, last.damping_nm_s_per_rad) == (10.0, 0.5)


def test_a_procedure_started_before_the_consoles_first_heartbeat_is_not_a_lost_console() -> None:
    with rig(200.0) as r:
        # The start is the clinician's action at the console, as ENABLE is: no heartbeat until the
        # test has enabled the drive (counted from nothing, the watchdog tripped at that enable).
        started = r.command(CommandKind.START_TEST, {"test": "motor_impedance"})
        assert started.ok, started.reason
        moving = ("ramping_up", "active")
        _until(r, "the test's enable", lambda s: s["safety_state"] in moving or s["fault"] != "")
        with _console(r):
            time.sleep(1.2)  # past the console timeout, counted from the start
            status = r.command(CommandKind.STATUS).data
            assert status["fault"] == "", status["fault_reason"]
            assert status["characterization"]["state"] == "running", status["characterization"]
            r.command(CommandKind.STOP)
            _until(r, "the test ended", lambda _: not r.runtime.characterization.active)
