"""SET_MODE's optional gait_timing, through the link to the controller runtime on the simulated EPOS
(the in-process rig of the design-gate tests: EposMaster on a virtual bus, LinkServer on loopback)."""

from __future__ import annotations

from controller.link.messages import CommandKind
from tests.controller.safety.test_enable_design_gate import rig


def test_set_mode_applies_and_reports_the_gait_timing_and_refuses_unknown_ones() -> None:
    with rig(200.0) as r:
        assert r.command(CommandKind.STATUS).data["gait_timing"] == "trajectory"  # as in the paper
        reply = r.command(CommandKind.SET_MODE, {"mode": "variable_impedance", "gait_timing": "online"})
        assert reply.ok, reply.reason
        assert reply.data["gait_timing"] == "online" and reply.data["mode"] == "variable_impedance"
        assert reply.data["engagement_remaining_s"] == 0.0  # nothing enabled, no spring engaging
        assert reply.data["pace_locked"] is False  # no walk yet: the patient's pace is not found
        assert r.runtime.chain.gait_timing.value == "online"

        bad = r.command(CommandKind.SET_MODE, {"mode": "variable_impedance", "gait_timing": "patient"})
        assert not bad.ok and bad.data["field"] == "gait_timing"
        assert "trajectory, online" in bad.reason
        assert r.command(CommandKind.STATUS).data["gait_timing"] == "online"  # nothing changed

        # Absent (or null) means the paper's reference timing again.
        reply = r.command(CommandKind.SET_MODE, {"mode": "variable_impedance", "gait_timing": None})
        assert reply.ok and reply.data["gait_timing"] == "trajectory"
        reply = r.command(CommandKind.SET_MODE, {"mode": "transparent"})
        assert reply.ok and reply.data["gait_timing"] == "trajectory"
        # Online timing is for variable impedance alone (its spring waits for the lock-on).
        fixed = {"stiffness_nm_per_rad": 20.0, "damping_nm_s_per_rad": 0.5}
        for mode, extra in (("fixed_impedance", fixed), ("transparent", {}), ("position_hold", {})):
            refused = r.command(CommandKind.SET_MODE, {"mode": mode, "gait_timing": "online", **extra})
            assert not refused.ok and refused.data["field"] == "gait_timing", (mode, refused.reason)
            assert "variable_impedance" in refused.reason
        status = r.command(CommandKind.STATUS).data
        assert status["mode"] == "transparent" and status["gait_timing"] == "trajectory"  # unchanged

