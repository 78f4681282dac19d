"""The knee assessments on the running controller against the simulated EPOS over CAN: the same
procedure as on the lockstep twin (tests/controller/assess/), here through the controller's loop,
its safety supervisor and the drive, recovering the simulated patients' known parameters.

Bounds as on the twin (see there), widened where the CAN path adds what the twin has not: the
TPDO set that misses its SYNC now and then (a tick's delay on the torque estimate and the knee
angle) and the supervisor's clamp on the velocity set-point. The reflex threshold within
0.1 rad/s, its gain within 30 %, the stiffnesses within 15 %, the flexion limit within 0.05 rad.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import asdict
from typing import Any

import pytest

from controller.assess.gravity import LegGravity
from controller.assess.twin import RESISTING, SPASTIC, resisting_figures, spastic_figures
from controller.link.messages import CommandKind
from controller.modes import PatientBehaviour
from controller.plant.parameters import default_parameters
from tests.integration.orthosis import Orthosis, calibrate, running_orthosis

pytestmark = pytest.mark.integration

BOUNDS = {
    "reflex threshold": 0.1,
    "reflex gain": 0.3 * SPASTIC.gain_nm_s_per_rad,
    "tone (mean passive stiffness)": 0.15 * SPASTIC.tone_stiffness_nm_per_rad,
    "stiffness": 0.15 * RESISTING.stiffness_nm_per_rad,
    "flexion limit": 0.05,
}
#: The simulated leg is Winter's 70 kg subject (controller/plant/parameters.py): 1.78 m tall, a
#: knee-to-malleolus length of 0.43 m, whose m g l the assessment computes from these two numbers.
LEG = {"body_mass_kg": 70.0, "shank_length_m": 0.43}


@pytest.fixture(scope="module")
def orthosis(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Orthosis]:
    tmp = tmp_path_factory.mktemp("assess")
    with running_orthosis(tmp, calibrate(tmp / "calibration"), behaviour=PatientBehaviour.COMPLIANT) as o:
        o.start_console_heartbeat()
        o.ok(CommandKind.HEARTBEAT)
        # The seated shank hangs at 90 deg; the first knee estimate read 0 there, and its jump
        # latches the knee speed fault before anything moved: reset it, as the clinician would.
        time.sleep(0.5)
        if o.ok(CommandKind.STATUS).data["fault"]:
            o.ok(CommandKind.RESET_FAULT)
        yield o


def assess(o: Orthosis, args: dict[str, Any], timeout_s: float) -> tuple[dict[str, Any], list[float]]:
    o.ok(CommandKind.ASSESS, args)
    seen: list[float] = []
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        status: dict[str, Any] = o.ok(CommandKind.STATUS).data["assessment"]
        if status["state"] != "running":
            result = o.ok(CommandKind.ASSESS, {"result": True}).data["result"] if status["has_result"] else {}
            _wait_ready(o)
            return {"status": status, **result}, seen
        seen.append(float(status["progress"]))
        time.sleep(0.25)
    raise AssertionError(f"assessment did not finish within {timeout_s} s")


def _wait_ready(o: Orthosis, timeout_s: float = 5.0) -> None:
    end = time.monotonic() + timeout_s
    while (status := o.ok(CommandKind.STATUS).data)["safety_state"] != "ready":
        assert time.monotonic() < end and not status["fault"], (status["fault_reason"], status["assessment"])
        time.sleep(0.1)


def test_gravity_of_the_simulated_leg_is_winters() -> None:
    leg = default_parameters(3).leg
    assumed = LegGravity.from_anthropometry(LEG["body_mass_kg"], LEG["shank_length_m"]).moment_nm
    assert assumed == pytest.approx(leg.gravity_stiffness_nm_per_rad, rel=0.02)


def test_refused_beyond_the_patients_limits(orthosis: Orthosis) -> None:
    o = orthosis
    o.ok(CommandKind.SET_LIMITS, {"torque_limit_nm": 5.0})
    try:
        refused = o.command(CommandKind.ASSESS, {"kind": "range_of_motion", **LEG, "torque_cap_nm": 8.0})
        assert not refused.ok and "torque_cap_nm" in refused.reason and "5" in refused.reason
    finally:
        o.ok(CommandKind.SET_LIMITS, {})
    fast = o.command(
        CommandKind.ASSESS, {"kind": "velocity_resistance", **LEG, "speeds_deg_per_s": [30, 90, 300]}
    )
    assert not fast.ok and "speed" in fast.reason
    missing = o.command(CommandKind.ASSESS, {"kind": "range_of_motion"})
    assert not missing.ok and "body_mass_kg" in missing.reason


def test_resisting_patient_stiffness_and_flexion_limit(orthosis: Orthosis) -> None:
    o = orthosis
    o.sim.set_behaviour(PatientBehaviour.RESISTING, asdict(RESISTING))
    result, progress = assess(o, {"kind": "passive_stiffness", **LEG}, 90.0)
    assert result["status"]["state"] == "succeeded", result["status"]
    assert any(0.1 < p < 0.9 for p in progress), progress
    for figure in resisting_figures(result):
        print(figure, figure.error)
        assert figure.error is not None and abs(figure.error) <= BOUNDS[figure.name], figure


def test_spastic_patient_threshold_gain_and_tone(orthosis: Orthosis) -> None:
    o = orthosis
    o.sim.set_behaviour(PatientBehaviour.SPASTIC, asdict(SPASTIC))
    result, _ = assess(o, {"kind": "velocity_resistance", **LEG}, 150.0)
    assert result["status"]["state"] == "succeeded", result["status"]
    for figure in spastic_figures(result):
        print(figure, figure.error)
        assert figure.error is not None and abs(figure.error) <= BOUNDS[figure.name], figure
    assert result["velocity_resistance"]["scale"]["tardieu_x"] == 2


def test_stop_ends_an_assessment(orthosis: Orthosis) -> None:
    o = orthosis
    o.sim.set_behaviour(PatientBehaviour.COMPLIANT)
    o.ok(CommandKind.ASSESS, {"kind": "range_of_motion", **LEG})
    time.sleep(3.0)
    o.ok(CommandKind.STOP)
    end = time.monotonic() + 10.0
    while (status := o.ok(CommandKind.STATUS).data["assessment"])["state"] == "running":
        assert time.monotonic() < end, status
        time.sleep(0.1)
    assert status["state"] == "failed" and "stop" in status["message"], status
    _wait_ready(o)
