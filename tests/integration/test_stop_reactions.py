"""The safe state of a stop, across processes: `genu sim` with the walking patient and `genu controller`.

The console's emergency stop, or a torque-limit trip, while the patient walks in transparent mode
must stop the device pushing without locking the worm gear under the leg (docs/safety.md, "The safe
state of a stop, measured"): the knee torque stays below the 15 N m design torque, the knee keeps
walking, and the fault is latched until the reset. With the drive's quick stop (the earlier
reaction, and the torque-limit stop's escalation to it while the lagging loop's torque stayed above
the trip) the drive leaves operation enabled and the wheel stops, the knee's travel bounded by the
spring's deflection (0.2-0.5 rad in 2 s, bench/bench_stop_reactions.py), so this test fails
against it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import pytest

from controller.contract.orthosis import ORTHOSIS
from controller.link.messages import CommandKind
from controller.modes import ControlMode, PatientBehaviour
from tests.integration.orthosis import Orthosis, calibrate, running_orthosis

DESIGN_TORQUE_NM = ORTHOSIS.design_torque_nm
#: The walker's knee swings about 1 rad per 3 s cycle; a held wheel leaves it the spring's deflection.
MIN_KNEE_TRAVEL_RAD = 0.35


@pytest.fixture(scope="module")
def calibration_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return calibrate(tmp_path_factory.mktemp("calibration"))


def _console_stop(o: Orthosis) -> None:
    assert o.link.estop("console stop", timeout_s=1.0).ok


def _torque_limit_trip(o: Orthosis) -> None:
    # The patient's limit narrowed below what walking puts on the knee: the zero-torque loop that
    # follows the stop still lags the leg beyond the new trip level, and yields to it.
    o.ok(CommandKind.SET_LIMITS, {"torque_limit_nm": 0.1})


@pytest.mark.parametrize(
    ("stop", "fault"), [(_console_stop, "emergency_stop"), (_torque_limit_trip, "torque_limit")]
)
def test_the_stop_of_a_walking_patient_is_compliant_and_stays_below_the_design_torque(
    tmp_path: Path, calibration_dir: Path, stop: Callable[[Orthosis], None], fault: str
) -> None:
    with running_orthosis(tmp_path, calibration_dir) as o:
        o.start_console_heartbeat()
        o.sim.set_behaviour(PatientBehaviour.WALKER)  # starts walking now, heel strike first
        o.ok(CommandKind.SET_MODE, {"mode": ControlMode.TRANSPARENT.value})
        o.ok(CommandKind.ENABLE)
        before = o.collect(4.0)
        assert before and before[-1].fault == "", f"fault before the stop: {before[-1].fault}"
        stop(o)
        after = o.collect(2.5)
        stopped = [s for s in after if s.fault]
        assert stopped, "the stop latched no fault"
        assert {s.fault for s in stopped} == {fault}, {s.fault for s in stopped}
        window = stopped[: int(2.0 * 200)]
        peak_nm = max(abs(s.measured_torque_nm) for s in window)
        knees = [s.knee_angle_rad for s in window]
        travel_rad = max(knees) - min(knees)
        states = {s.drive_state for s in window}
        print(
            f"walking patient, {fault}: peak knee torque {peak_nm:.1f} N m "
            f"(before the stop {max(abs(s.measured_torque_nm) for s in before):.1f}), "
            f"knee travel {travel_rad:.2f} rad in {len(window) / 200:.1f} s, drive states {sorted(states)}"
        )
        assert peak_nm < DESIGN_TORQUE_NM
        assert travel_rad > MIN_KNEE_TRAVEL_RAD, "the knee was held: the stop locked the gear"
        # The torque loop kept running: the drive was never told to quick stop or to power off.
        assert states == {"operation_enabled"}, sorted(states)
        assert all(abs(s.desired_torque_nm) == 0.0 for s in window[2:]), "torque allowed after the stop"
        status = o.ok(CommandKind.STATUS).data
        assert status["safety_state"] == "stopped_fault" and status["fault"]
        refused = o.command(CommandKind.ENABLE)
        assert not refused.ok and "reset" in refused.reason
        o.ok(CommandKind.SET_LIMITS, {})  # the configured limits again, between motions
        o.ok(CommandKind.RESET_FAULT)
        time.sleep(0.1)
        assert o.ok(CommandKind.STATUS).data["safety_state"] in ("ready", "inhibited")
