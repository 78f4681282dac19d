"""A schedule the patient's torque limit cannot hold is flagged when it is chosen: the expected
peak torque from the reference trajectory and the stiffness (backend/schedule_torque.py)."""

from __future__ import annotations

import math

import pytest

from backend.context import Role
from backend.schedule_torque import expected_peak
from backend.schedules import Phase
from controller.control.gait_reference import GaitReference
from tests.backend.conftest import Env


def _phases(*ks: float) -> list[dict[str, object]]:
    bounds = [0, 60, 85, 100][: len(ks) + 1] if len(ks) == 3 else [0, 60, 100]
    return [
        {"start_percent": bounds[i], "end_percent": bounds[i + 1], "stiffness_nm_per_rad": k,
         "damping_nm_s_per_rad": 0, "reference": "trajectory", "equilibrium_angle_deg": None,
         "transition_s": 0.05}
        for i, k in enumerate(ks)
    ]  # fmt: skip


def test_the_peak_is_the_stiffness_times_the_reach_to_the_far_end_of_the_walking_range() -> None:
    ref = GaitReference()
    angles = [ref.angle_rad(i / 2000) for i in range(2000)]
    low, high = min(angles), max(angles)
    one = [Phase.model_validate(p) for p in _phases(10.0, 10.0)]
    peak, _, deviation = expected_peak(one)
    # Some phase reaches from one end of the range of walking to the other.
    assert deviation == pytest.approx(high - low, rel=1e-3)
    assert peak == pytest.approx(10.0 * (high - low), rel=1e-3)
    held = Phase.model_validate(
        {**_phases(50.0, 1.0)[0], "reference": "equilibrium", "equilibrium_angle_deg": math.degrees(low)}
    )
    assert expected_peak([held])[0] == pytest.approx(50.0 * (high - low), rel=1e-3)


def test_the_issue_s_schedule_is_flagged_and_a_gentle_one_holds(env: Env) -> None:
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client, torque_limit_nm=10.0)
    stiff = client.post(
        f"/api/patients/{patient['id']}/schedules",
        json={"name": "120/100/25", "phases": _phases(120, 100, 25)},
    ).json()
    check = client.get(f"/api/schedule-versions/{stiff['latest']['id']}/torque-check").json()
    assert check["holds"] is False and check["torque_limit_nm"] == 10.0
    assert check["phase_number"] == 1 and check["stiffness_nm_per_rad"] == 120
    assert check["expected_peak_nm"] > 12.0  # past the trip of a 10 N·m limit
    gentle = client.post(
        f"/api/patients/{patient['id']}/schedules", json={"name": "8/3", "phases": _phases(8, 3)}
    ).json()
    check = client.get(f"/api/schedule-versions/{gentle['latest']['id']}/torque-check").json()
    assert check["holds"] is True and check["expected_peak_nm"] <= 10.0


def test_the_figures_docs_safety_quotes() -> None:
    cep = [Phase.model_validate(p) for p in _phases(100.0, 25.0)]
    gentle = [Phase.model_validate(p) for p in _phases(8.0, 3.0)]
    assert expected_peak(cep)[0] == pytest.approx(98.0, abs=0.5)
    assert expected_peak(gentle)[0] == pytest.approx(7.8, abs=0.05)
    assert math.degrees(expected_peak(gentle)[2]) == pytest.approx(56.0, abs=0.5)
