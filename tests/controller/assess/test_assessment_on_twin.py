"""The assessments on the simulated orthosis (lockstep twin) recover the simulated patients' known
parameters.

Bounds: the threshold within 0.05 rad/s (3 deg/s, a third of the slowest speed step a clinician
can tell apart); the reflex gain within 20 % and the stiffnesses within 10 %: the shank rings on the
spring (a lightly damped mode near 2 Hz) and what the fit of inertia and viscosity leaves of it is
about 0.6 N m rms, against 1 to 4 N m of reflex and 3 N m of elastic resistance over the range; the
flexion limit within 0.04 rad, the distance the slow sweep covers while the torque estimate's
50 Hz filter and the one-tick delay catch up, plus braking.
"""

from __future__ import annotations

import pytest

from controller.assess.twin import RESISTING, SPASTIC, assess_twin, resisting_figures, spastic_figures
from controller.contract.enums import AssessmentKind

BOUNDS = {
    "reflex threshold": 0.05,
    "reflex gain": 0.2 * SPASTIC.gain_nm_s_per_rad,
    "tone (mean passive stiffness)": 0.1 * SPASTIC.tone_stiffness_nm_per_rad,
    "stiffness": 0.1 * RESISTING.stiffness_nm_per_rad,
    "flexion limit": 0.04,
}


@pytest.fixture(scope="module")
def spastic() -> dict[str, object]:
    return assess_twin(SPASTIC, AssessmentKind.VELOCITY_RESISTANCE)


def test_spastic_patient_threshold_gain_and_tone(spastic: dict[str, object]) -> None:
    for figure in spastic_figures(spastic):
        assert figure.error is not None, figure
        assert abs(figure.error) <= BOUNDS[figure.name], figure


def test_spastic_patient_catches_and_grades(spastic: dict[str, object]) -> None:
    vr = spastic["velocity_resistance"]
    assert isinstance(vr, dict)
    strokes = vr["strokes"]
    # Faster strokes meet more resistance (the reflex grows with speed beyond the threshold).
    assert strokes[-1]["mean_resistance_nm"] > strokes[0]["mean_resistance_nm"] + 0.5
    assert vr["catch_angle_rad"] is not None
    assert vr["scale"]["tardieu_x"] == 2
    assert vr["scale"]["limits"]


def test_resisting_patient_stiffness_and_range() -> None:
    result = assess_twin(RESISTING, AssessmentKind.PASSIVE_STIFFNESS)
    assert "velocity_resistance" not in result
    rom = result["range_of_motion"]
    assert rom["flexion_limited_by"] == "resistance"
    for figure in resisting_figures(result):
        assert figure.error is not None, figure
        assert abs(figure.error) <= BOUNDS[figure.name], figure
