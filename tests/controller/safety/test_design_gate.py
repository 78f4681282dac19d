"""The design gate's verdicts, refusals and cache (the runtime side is test_enable_design_gate.py)."""

from __future__ import annotations

import math

import pytest

from controller.control.design_check import DesignCheck
from controller.control.torque import make_torque_controller
from controller.errors import CommandRejected
from controller.modes import TorqueControllerKind
from controller.safety.design_gate import DesignGate, LoopModel, verdict_of

MODEL = LoopModel.for_spring(3)
HINF = TorqueControllerKind.HINF


@pytest.mark.parametrize(
    ("check", "passed", "words"),
    [
        (DesignCheck(False, math.inf, math.inf, math.nan, "closed loop unstable", 1.2), False, "|z| < 1"),
        (
            DesignCheck(True, 5.9, 60.0, 4.0, "stable"),
            False,
            "gain margin 5.9 dB is below the minimum 6.0 dB",
        ),
        (
            DesignCheck(True, 12.0, 29.0, 4.0, "stable"),
            False,
            "phase margin 29.0 deg is below the minimum 30.0",
        ),
        (DesignCheck(True, math.nan, 60.0, 4.0, "stable"), False, "gain margin nan dB"),
        (DesignCheck(True, math.inf, 60.0, 4.0, "stable"), True, "stable"),
        (DesignCheck(True, 6.0, 30.0, 4.0, "stable"), True, "stable"),
    ],
)
def test_verdict_names_the_margin_and_its_limit(check: DesignCheck, passed: bool, words: str) -> None:
    verdict = verdict_of(check, MODEL, HINF, 200.0)
    assert verdict.passed is passed
    assert words in verdict.reason
    status = verdict.as_status()
    assert status["state"] == ("passed" if passed else "failed")
    assert all(v is None or not isinstance(v, float) or math.isfinite(v) for v in status.values())


def test_controllers_with_the_same_matrices_share_one_check() -> None:
    gate = DesignGate(MODEL)
    first = make_torque_controller(HINF, 0.005)
    verdict = gate.prime(first)
    assert verdict.passed and verdict.loop_rate_hz == pytest.approx(200.0)
    again = make_torque_controller(HINF, 0.005)
    assert gate.verdict(again) is verdict  # cached, not computed again
    assert gate.verdict(make_torque_controller(HINF, 0.001)) is None  # another rate: another loop


def test_enable_is_refused_while_the_check_runs_then_decided_by_it() -> None:
    gate = DesignGate(LoopModel.for_spring(3, min_phase_margin_deg=89.0))
    pi = make_torque_controller(TorqueControllerKind.PI, 0.005)
    with pytest.raises(CommandRejected, match="still running") as pending:
        gate.require_enable(pi)
    assert pending.value.field == "torque_controller"
    assert gate.wait_idle(10.0)
    with pytest.raises(CommandRejected, match=r"phase margin .* below the minimum 89\.0 deg"):
        gate.require_enable(pi)
