"""The schedule proposed from an assessment is one the patient's torque limit holds: each phase's
stiffness is capped by the session form's own check (backend/schedule_torque.py)."""

from __future__ import annotations

from typing import Any

import pytest

from backend.schedule_proposal import CEP_STANCE_NM_PER_RAD, propose
from backend.schedule_torque import expected_peak


def _result(passive_nm_per_rad: float) -> dict[str, Any]:
    # The range is wide and ended by the orthosis, not the knee's resistance: no range cap applies.
    return {
        "range_of_motion": {
            "extension_limit_rad": -0.05,
            "flexion_limit_rad": 1.9,
            "resistance_threshold_nm": 6.0,
            "extension_limited_by": "range",
            "flexion_limited_by": "range",
        },
        "passive_stiffness": {"segments": [{"stiffness_nm_per_rad": passive_nm_per_rad}]},
    }


@pytest.mark.parametrize("limit_nm", [5.0, 10.0, 15.0])
def test_each_proposed_phase_is_held_by_the_patients_torque_limit(limit_nm: float) -> None:
    proposal = propose(1, _result(4.0), limit_nm)
    for number, phase in enumerate(proposal.schedule, start=1):
        peak, _, _ = expected_peak([phase])
        assert peak <= limit_nm, (number, phase, peak)
        rule = proposal.phases[number - 1].stiffness.rule
        assert f"{limit_nm:g} N m torque limit" in rule, rule
    # The whole schedule, as the session form judges it.
    assert expected_peak(proposal.schedule)[0] <= limit_nm


def test_a_limit_that_holds_the_cep_values_leaves_them_as_they_are() -> None:
    proposal = propose(1, _result(4.0), 500.0)
    stance, swing = proposal.phases
    assert stance.stiffness.value == CEP_STANCE_NM_PER_RAD and "capped" not in stance.stiffness.rule
    assert swing.stiffness.value == pytest.approx(29.0) and "capped" not in swing.stiffness.rule
