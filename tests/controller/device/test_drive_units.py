"""The drive layer's SI view (controller/control/drive_units.py) of what each drive reports."""

from __future__ import annotations

import math
from typing import Any

import pytest

from controller.contract.orthosis import OrthosisDescription
from controller.control.drive_units import UNITS, DriveUnits
from controller.device.cia402 import DriveState
from controller.device.drive_io import DriveCommand, DriveFeedback
from controller.device.epos_master import EposMaster
from controller.device.sim_node import SimulatedEpos
from controller.errors import ConfigurationError


def _run(master: EposMaster, sim: SimulatedEpos, clock: Any, rpm: int, ticks: int) -> DriveFeedback:
    feedback = master.wait_feedback(0.5)
    for _ in range(ticks):
        for _ in range(5):
            clock.advance(0.001)
            sim.advance(0.001)
        master.sync()
        feedback = master.wait_feedback(0.5)
        master.step(DriveState.OPERATION_ENABLED)
        master.write_command(DriveCommand(master.controlword, rpm))
    return feedback


def test_every_drive_reads_in_si_what_the_motor_does(
    any_master: EposMaster, any_sim: SimulatedEpos, clock: Any, motor: Any
) -> None:
    master, sim = any_master, any_sim  # the EPOS 24/5 and the generic CiA 402 drive
    master.boot()
    master.drive_to(DriveState.OPERATION_ENABLED)
    feedback = _run(master, sim, clock, 1200, 40)
    si = UNITS.measurement(feedback)
    # The test motor, in SI, from its own state (rev, rpm, A), not from the counts the drive sent.
    assert si.motor_velocity_rad_per_s == pytest.approx(motor.velocity_rpm * 2 * math.pi / 60, abs=1.6)
    assert si.motor_angle_rad == pytest.approx(motor.position_rev * 2 * math.pi, abs=0.1)
    assert si.knee_angle_rad == pytest.approx(motor.position_rev * 2 * math.pi / 150, abs=0.01)
    assert si.current_a == pytest.approx(motor.current, abs=0.006)  # mA on the EPOS, per mille on CiA 402
    assert si.current_a > 0.1 and si.fresh and si.statusword == feedback.statusword


def test_the_conversion_follows_the_orthosis_description() -> None:
    feedback = DriveFeedback(0x0637, 8192, 600, 1000, 1500, 2.0)
    ours = UNITS.measurement(feedback)
    other = DriveUnits(OrthosisDescription(motor_counts_per_rev=8192, knee_counts_per_rev=4000)).measurement(
        feedback
    )
    assert ours.motor_angle_rad == pytest.approx(4 * math.pi)  # 8192 counts at 4096 per rev
    assert other.motor_angle_rad == pytest.approx(2 * math.pi)
    assert ours.knee_angle_rad == pytest.approx(math.pi) and other.knee_angle_rad == pytest.approx(
        math.pi / 2
    )
    assert ours.motor_velocity_rad_per_s == pytest.approx(20 * math.pi)  # 600 rpm
    assert ours.current_a == 1.5 and ours.timestamp_s == 2.0


def test_an_encoder_no_orthosis_has_is_refused_before_any_conversion() -> None:
    with pytest.raises(ConfigurationError, match="motor_counts_per_rev"):
        DriveUnits(OrthosisDescription(motor_counts_per_rev=4095))
