"""STATUS names the configured limits, which a patient's SET_LIMITS may narrow but never widen: the
backend's patient form takes its maxima from them (backend/limits.py)."""

from __future__ import annotations

from controller.link.messages import CommandKind
from tests.controller.safety.test_enable_design_gate import rig


def test_status_keeps_the_configured_limits_while_a_patient_narrows_them() -> None:
    with rig(200.0) as r:
        configured = r.command(CommandKind.STATUS).data["configured_limits"]
        assert configured["torque_limit_nm"] == r.runtime.settings.torque_limit_nm
        assert configured["knee_max_rad"] == r.runtime.settings.knee_max_rad

        narrowed = r.command(CommandKind.SET_LIMITS, {"torque_limit_nm": 6.0, "knee_max_rad": 1.2})
        assert narrowed.ok, narrowed.reason
        assert narrowed.data["torque_limit_nm"] == 6.0  # the patient's limit in force ...
        assert narrowed.data["configured_limits"] == configured  # ... the configured one unchanged

        wider = configured["torque_limit_nm"] + 1.0
        refused = r.command(CommandKind.SET_LIMITS, {"torque_limit_nm": wider})
        assert not refused.ok and refused.data["field"] == "torque_limit_nm"
