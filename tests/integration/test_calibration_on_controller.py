"""CALIBRATE on the running controller against the simulated EPOS in another process, over CAN.

The procedure runs in a worker thread of `genu controller` while its loop keeps ticking; the test
plays the backend: it answers the knee-fixture request by setting the simulated patient, confirms,
and watches STATUS.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import pytest

from controller.identify.controller_dut import fixture_behaviour
from controller.identify.dut import FreeKnee, HeldKnee
from controller.link.messages import CommandKind
from controller.modes import PatientBehaviour
from controller.plant.parameters import default_parameters
from tests.integration.orthosis import Orthosis, running_orthosis

pytestmark = pytest.mark.integration

OUTPUT_COUNT_RAD = 2 * math.pi / 2000


def calibration_status(o: Orthosis) -> dict[str, Any]:
    status: dict[str, Any] = o.ok(CommandKind.STATUS).data["calibration"]
    return status


def play_backend_until_done(o: Orthosis, timeout_s: float) -> dict[str, Any]:
    """Provide each fixture the procedure asks for on the simulator, confirm it, wait for the end."""
    end = time.monotonic() + timeout_s
    fixtures = {"free": FreeKnee(), "held": HeldKnee()}
    while time.monotonic() < end:
        status = calibration_status(o)
        if status["state"] != "running":
            return status
        if status["fixture"]:
            knee = o.telemetry.receive(0.1)
            if status["fixture"] == "free" and knee:
                o.sim.set_thigh_angle(knee[-1].knee_angle_rad)  # the shank hangs where it is
            o.sim.set_behaviour(fixture_behaviour(fixtures[status["fixture"]]))
            o.ok(CommandKind.CALIBRATE, {"confirm": True})
        time.sleep(0.1)
    raise AssertionError(f"calibration did not finish within {timeout_s} s: {calibration_status(o)}")


def test_backlash_recentring_on_the_running_controller_then_spring_refused(tmp_path: Path) -> None:
    calibration_dir = tmp_path / "calibration"  # nothing stored: the controller starts uncalibrated
    with running_orthosis(tmp_path, calibration_dir, behaviour=PatientBehaviour.HELD) as o:
        o.start_console_heartbeat()
        status = o.ok(CommandKind.STATUS).data
        assert status["calibrated"] is False and status["calibration"]["state"] == "idle"
        refused = o.command(CommandKind.ENABLE)
        assert not refused.ok and "calibration" in refused.reason

        spring = o.command(CommandKind.CALIBRATE, {"procedure": "spring"})
        assert not spring.ok and "torque sensor" in spring.reason

        started = o.ok(CommandKind.CALIBRATE, {"procedure": "backlash"})
        assert started.data["calibration"]["state"] == "running"
        again = o.command(CommandKind.CALIBRATE, {"procedure": "backlash"})
        assert not again.ok

        final = play_backend_until_done(o, 40.0)
        assert final["state"] == "succeeded", final
        assert final["progress"] == 1.0

        print(f"backlash on the running controller: {final['message']}")
        stored = json.loads((calibration_dir / "spring-3.json").read_text())
        truth = default_parameters(3).spring.backlash_rad
        assert abs(stored["backlash_rad"] - truth) <= OUTPUT_COUNT_RAD, (stored["backlash_rad"], truth)
        # The stiffness is kept (published, CEP 2015 Table 2): there is no torque sensor to measure it.
        published = default_parameters(3).spring
        assert stored["stiffness_compression_nm_per_rad"] == pytest.approx(
            published.stiffness_compression_nm_per_rad, rel=0.2
        )

        status = o.ok(CommandKind.STATUS).data
        assert status["calibrated"] is True
        assert status["safety_state"] == "ready"
        assert not status["fault"]

        # Refused while a session is moving.
        o.ok(CommandKind.ENABLE)
        moving = o.command(CommandKind.CALIBRATE, {"procedure": "backlash"})
        assert not moving.ok and "moving" in moving.reason
        o.ok(CommandKind.DISABLE)
        end = time.monotonic() + 5.0
        while o.ok(CommandKind.STATUS).data["enabled"]:
            assert time.monotonic() < end, "did not stop"
            time.sleep(0.05)

        # A fault aborts a running procedure: the emergency stop while the motor creeps.
        o.ok(CommandKind.CALIBRATE, {"procedure": "backlash"})
        end = time.monotonic() + 5.0
        while not calibration_status(o)["fixture"]:
            assert time.monotonic() < end, calibration_status(o)
            time.sleep(0.05)
        o.ok(CommandKind.CALIBRATE, {"confirm": True})
        time.sleep(0.5)
        o.ok(CommandKind.ESTOP, {"reason": "test stop during calibration"})
        end = time.monotonic() + 5.0
        while (aborted := calibration_status(o))["state"] == "running":
            assert time.monotonic() < end, aborted
            time.sleep(0.05)
        assert aborted["state"] == "failed" and "fault" in aborted["message"], aborted
        # The stored calibration from before is still the one in use.
        assert o.ok(CommandKind.STATUS).data["calibrated"] is True
