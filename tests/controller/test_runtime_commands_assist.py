"""What ends assist-as-needed on the controller runtime, through the link on the simulated EPOS (the
in-process rig of the design-gate tests): the therapist's own mode or schedule once accepted, a
procedure, the session's close; never a refused command."""

from __future__ import annotations

import pytest

from controller.control.impedance import MAX_STIFFNESS_NM_PER_RAD
from controller.link.messages import CommandKind, Reply
from tests.controller.safety.test_enable_design_gate import Rig, rig


def _start_assist(r: Rig) -> Reply:
    assert r.command(CommandKind.SET_MODE, {"mode": "variable_impedance"}).ok
    bounds = [[0.0, MAX_STIFFNESS_NM_PER_RAD] for _ in r.runtime.chain.schedule.phases]
    started = r.command(CommandKind.ASSIST, {"action": "start", "bounds": bounds})
    assert started.ok, started.reason
    assert started.data["assist"]["active"] is True
    return started


def test_a_refused_mode_or_schedule_leaves_assist_as_needed_running_an_accepted_one_ends_it() -> None:
    with rig(200.0) as r:
        _start_assist(r)

        refused = r.command(CommandKind.SET_MODE, {"mode": "transparent", "gait_timing": "online"})
        assert not refused.ok and refused.data["field"] == "gait_timing"
        bad_schedule = r.command(CommandKind.LOAD_SCHEDULE, {"schedule": {"phases": []}})
        assert not bad_schedule.ok
        status = r.command(CommandKind.STATUS).data
        assert status["assist"]["active"] is True and status["mode"] == "variable_impedance"

        schedule = r.runtime.chain.schedule.to_dict()
        accepted = r.command(CommandKind.LOAD_SCHEDULE, {"schedule": schedule})
        assert accepted.ok and accepted.data["assist"] == {"active": False}, accepted.reason

        _start_assist(r)
        accepted = r.command(CommandKind.SET_MODE, {"mode": "transparent"})
        assert accepted.ok and accepted.data["assist"] == {"active": False}


def test_the_sessions_close_ends_assist_as_needed() -> None:
    # The next session starts on its own schedule.
    with rig(200.0) as r:
        _start_assist(r)
        closed = r.command(CommandKind.CLOSE_SESSION, {"session": "rig"})
        assert closed.ok, closed.reason
        assert closed.data["assist"] == {"active": False}


@pytest.mark.parametrize(
    ("kind", "args"),
    [
        (CommandKind.CALIBRATE, {"procedure": "backlash"}),
        (CommandKind.START_TEST, {"test": "motor_impedance"}),
        (CommandKind.ASSESS, {"kind": "range_of_motion", "body_mass_kg": 70.0, "shank_length_m": 0.43}),
    ],
)
def test_a_procedure_ends_assist_as_needed(kind: CommandKind, args: dict[str, object]) -> None:
    # A procedure's motion is no walk to adapt the schedule to (docs/safety.md).
    with rig(200.0) as r:
        _start_assist(r)
        started = r.command(kind, args)
        assert started.ok, started.reason
        assert started.data["assist"] == {"active": False}
        r.command(CommandKind.DISABLE)  # ends the procedure before the rig stops


def test_assist_cannot_start_or_reset_while_a_procedure_runs() -> None:
    # Started during a procedure it would adapt the schedule to the procedure's motion; its reset
    # would load a schedule that LOAD_SCHEDULE itself is refused.
    with rig(200.0) as r:
        assert r.command(CommandKind.SET_MODE, {"mode": "variable_impedance"}).ok
        assert r.command(CommandKind.CALIBRATE, {"procedure": "backlash"}).ok
        bounds = [[0.0, MAX_STIFFNESS_NM_PER_RAD] for _ in r.runtime.chain.schedule.phases]
        for args in ({"action": "start", "bounds": bounds}, {"action": "reset"}):
            refused = r.command(CommandKind.ASSIST, args)
            assert not refused.ok and "refused while a calibration" in refused.reason, refused.reason
        assert r.command(CommandKind.STATUS).data["assist"] == {"active": False}
        r.command(CommandKind.DISABLE)  # ends the calibration
