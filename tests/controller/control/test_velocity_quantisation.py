"""The torque loop's design check with the drive's velocity as it measures it (1 qc/ms per ms)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.control.design_check import LoopPlant, check_torque_controller
from controller.control.published import actuator_model
from controller.control.torque import make_torque_controller
from controller.control.velocity_quantisation import torque_ripple_rms_nm
from controller.device.epos_objects import velocity_step_rpm
from controller.modes import TorqueControllerKind


def _response(plant: LoopPlant, f_hz: np.ndarray) -> np.ndarray:
    num, den = plant.transfer_function()
    s = 1j * 2 * np.pi * f_hz
    return np.asarray(np.polyval(num, s) / np.polyval(den, s))


def test_a_short_average_is_eq_14_and_leaves_the_margins() -> None:
    model = actuator_model(3)
    f = np.array([0.5, 5.0, 50.0])
    exact, averaged = LoopPlant(model), LoopPlant(model, velocity_average_s=1e-6)
    a_f, e_f = _response(averaged, f), _response(exact, f)
    assert np.all(np.abs(a_f - e_f) <= 1e-3 * np.abs(e_f))
    controller = make_torque_controller(TorqueControllerKind.HINF, 1 / 200, spring_number=3)
    a = check_torque_controller(controller, exact)
    b = check_torque_controller(controller, LoopPlant(model, velocity_average_s=1e-4))
    assert b.stable and abs(a.gain_margin_db - b.gain_margin_db) < 0.2
    assert abs(a.phase_margin_deg - b.phase_margin_deg) < 0.5


def test_table_3_velocity_loop_cannot_take_the_1_ms_count_difference() -> None:
    # Eq. 14's velocity PI (Table 3) closes the drive's loop near 2.7 kHz; half a millisecond of
    # measurement delay makes it unstable, so the published inner loop assumes the exact velocity.
    def unstable(window_s: float, spring: int = 3) -> bool:
        _, den = LoopPlant(actuator_model(spring), velocity_average_s=window_s).transfer_function()
        return bool(max(np.roots(den).real) > 0.0)

    assert all(unstable(0.00024, n) and not unstable(0.00023, n) for n in (1, 2, 3))  # docs/epos24.md
    plant = LoopPlant(actuator_model(3), velocity_average_s=0.001)
    assert unstable(0.001)
    controller = make_torque_controller(TorqueControllerKind.HINF, 1 / 200, spring_number=3)
    check = check_torque_controller(controller, plant)
    assert not check.stable


def test_quantisation_ripple_is_small_and_scales_with_the_step() -> None:
    step_rpm = velocity_step_rpm(4096)
    assert step_rpm == pytest.approx(14.6484, abs=1e-4)
    step = step_rpm * 2 * math.pi / 60  # rad/s
    ripple = [torque_ripple_rms_nm(actuator_model(n), step) for n in (1, 2, 3)]
    assert ripple == sorted(ripple)  # stiffer spring, more torque per motor-velocity error
    assert 0.005 < ripple[2] < 0.02  # N m rms: far below one knee encoder count (0.33 N m, spring 3)
    assert torque_ripple_rms_nm(actuator_model(3), 2 * step) == pytest.approx(2 * ripple[2], rel=1e-6)
    assert torque_ripple_rms_nm(actuator_model(3), 0.0) == 0.0
    with pytest.raises(ValueError):
        torque_ripple_rms_nm(actuator_model(3), float("nan"))
