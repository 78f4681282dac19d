"""Motion commands only inside a session the backend opened, on a running controller against the
simulated EPOS in-process (the rig of the design-gate tests, whose session this test closes)."""

from __future__ import annotations

import time

from controller.link.messages import CommandKind
from tests.controller.safety.test_enable_design_gate import rig

MOTION = [
    (CommandKind.SET_LIMITS, {"knee_min_rad": -0.1, "knee_max_rad": 2.0}),
    (CommandKind.SET_MODE, {"mode": "transparent"}),
    (CommandKind.LOAD_SCHEDULE, {"schedule": {}}),
    (CommandKind.ENABLE, {}),
    (CommandKind.START_TEST, {"test": "motor_impedance"}),
    (CommandKind.CALIBRATE, {"procedure": "backlash"}),
    (CommandKind.RESET_FAULT, {}),
    (CommandKind.SET_IMPEDANCE, {"stiffness_nm_per_rad": 10.0, "damping_nm_s_per_rad": 0.1}),
]


def test_motion_commands_outside_a_session_are_refused_with_the_reason_and_stops_are_not() -> None:
    with rig(200.0) as r:
        before = r.command(CommandKind.STATUS).data
        assert before["session"] == "rig" and before["session_account"] == "tests"
        assert r.command(CommandKind.CLOSE_SESSION, {"session": "rig"}).ok
        for kind, args in MOTION:
            reply = r.command(kind, args)
            assert not reply.ok and reply.data["field"] == "session", (kind, reply)
            assert "no session is open" in reply.reason
        limits_before = before["torque_limit_nm"]
        assert r.command(CommandKind.STATUS).data["torque_limit_nm"] == limits_before
        for kind in (CommandKind.STATUS, CommandKind.HEARTBEAT, CommandKind.STOP, CommandKind.DISABLE):
            assert r.command(kind).ok, kind
        assert r.command(CommandKind.ESTOP, {"reason": "test"}).ok
        after = r.command(CommandKind.STATUS).data
        assert after["safety_state"] == "stopped_fault" and after["session"] == ""
        # Resetting the stop needs a session too; inside one it works.
        assert not r.command(CommandKind.RESET_FAULT).ok
        assert r.command(CommandKind.OPEN_SESSION, {"session": "session-7", "account": "clin"}).ok
        assert r.command(CommandKind.RESET_FAULT).ok
        assert r.command(CommandKind.SET_LIMITS, {"torque_limit_nm": 5.0}).ok
        assert r.command(CommandKind.STATUS).data["torque_limit_nm"] == 5.0


def test_one_session_at_a_time_and_closing_it_stops_the_motion() -> None:
    with rig(200.0) as r:
        other = r.command(CommandKind.OPEN_SESSION, {"session": "session-8", "account": "clin"})
        assert not other.ok and "session rig is open" in other.reason
        assert r.command(CommandKind.OPEN_SESSION, {"session": "rig", "account": "tests"}).ok  # again
        bad = r.command(CommandKind.OPEN_SESSION, {"session": "a b", "account": "x"})
        assert not bad.ok and bad.data["field"] == "session"
        assert not r.command(CommandKind.CLOSE_SESSION, {"session": "session-8"}).ok
        reply = r.enable()
        assert reply.ok, reply.reason
        assert r.command(CommandKind.STATUS).data["enabled"]
        closed = r.command(CommandKind.CLOSE_SESSION, {"session": "rig"})
        assert closed.ok and closed.data["session"] == ""
        end = time.monotonic() + 3.0  # the clinician's stop: the torque ramps down, then READY
        while r.command(CommandKind.STATUS).data["enabled"]:
            assert time.monotonic() < end, "closing the session did not stop the motion"
            time.sleep(0.05)
        assert not r.command(CommandKind.ENABLE).ok


def test_closing_the_session_after_an_emergency_stop_takes_the_power_stage_off() -> None:
    with rig(200.0) as r:
        assert r.command(CommandKind.HEARTBEAT, {"source": "console"}).ok
        assert r.enable().ok
        time.sleep(0.1)
        assert r.client.estop("stop key").ok
        time.sleep(0.1)
        status = r.command(CommandKind.STATUS).data
        assert status["safety_state"] == "stopped_fault" and status["drive_state"] == "operation_enabled"
        assert r.command(CommandKind.CLOSE_SESSION, {"session": "rig"}).ok
        end = time.monotonic() + 2.0
        while r.command(CommandKind.STATUS).data["drive_state"] == "operation_enabled":
            assert time.monotonic() < end, "the power stage stayed on outside a session"
            time.sleep(0.05)


def test_a_procedure_is_refused_while_a_fault_is_latched_and_starts_once_it_is_reset() -> None:
    procedures: list[tuple[CommandKind, dict[str, object], str]] = [
        (CommandKind.START_TEST, {"test": "motor_impedance"}, "test"),
        (CommandKind.CALIBRATE, {"procedure": "backlash"}, "procedure"),
        (
            CommandKind.ASSESS,
            {"kind": "range_of_motion", "body_mass_kg": 70.0, "shank_length_m": 0.43},
            "kind",
        ),
    ]
    with rig(200.0) as r:
        assert r.command(CommandKind.ESTOP, {"reason": "test"}).ok
        for kind, args, field in procedures:
            # Its enable would be refused, and a reset meanwhile would let it enable unasked.
            refused = r.command(kind, args)
            assert not refused.ok and refused.data["field"] == field, (kind, refused.reason)
            assert refused.reason.startswith("The "), refused.reason  # e.g. "The backlash calibration"
            assert "cannot start while the orthosis is stopped by fault emergency_stop" in refused.reason
            assert "reset the fault, then start it again" in refused.reason, refused.reason
        assert r.command(CommandKind.RESET_FAULT).ok
        started = r.command(CommandKind.CALIBRATE, {"procedure": "backlash"})
        assert started.ok, started.reason
        assert r.command(CommandKind.STOP).ok
