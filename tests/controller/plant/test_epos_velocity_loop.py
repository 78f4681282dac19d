import math

import pytest

from controller.plant.epos_velocity_loop import EposVelocityLoop
from controller.plant.parameters import DriveParameters


def test_current_saturates_at_peak_and_integrator_does_not_wind_up() -> None:
    d = DriveParameters()
    loop = EposVelocityLoop(d)
    loop.set_target(500.0)
    for _ in range(200):
        i = loop.update(0.0, 1e-3)
    assert i == pytest.approx(d.peak_current_a)
    assert abs(loop.integral_a) <= d.peak_current_a
    # Once the shaft reaches the target the demand falls at once: no wound-up integral to unload.
    loop.measured_velocity_rad_per_s = 500.0
    assert loop.update(500.0, 1e-3) <= d.peak_current_a + 1e-12
    assert abs(loop.update(500.0, 1e-3)) <= d.peak_current_a


def test_thermal_limit_falls_back_to_continuous_current() -> None:
    d = DriveParameters()
    loop = EposVelocityLoop(d)
    loop.set_target(800.0)
    dt = 1e-3
    seconds = 0.0
    while loop.current_limit_a == d.peak_current_a and seconds < 200.0:
        loop.update(0.0, dt)
        seconds += dt
    # i^2 low-passed with 41.6 s reaches 25 A^2 from 100 A^2 after 41.6 ln(100/75) = 12 s.
    assert seconds == pytest.approx(41.6 * math.log(100 / 75), rel=0.02)
    assert loop.update(0.0, dt) == pytest.approx(d.continuous_current_a)


def test_target_clamped_to_maximum_speed() -> None:
    d = DriveParameters()
    loop = EposVelocityLoop(d)
    loop.set_target(1e6)
    assert loop.target_velocity_rad_per_s == pytest.approx(8200 * 2 * math.pi / 60)
    loop.set_target(-1e6)
    assert loop.target_velocity_rad_per_s == pytest.approx(-8200 * 2 * math.pi / 60)
    loop.set_target(float("nan"))
    assert loop.target_velocity_rad_per_s == 0.0


def test_unsaturated_law_is_pi_on_filtered_velocity() -> None:
    d = DriveParameters()
    loop = EposVelocityLoop(d)
    loop.set_target(10.0)
    dt = 1e-3
    i = loop.update(0.0, dt)
    assert i == pytest.approx(d.velocity_kp_a_per_rad_s * 10.0 + d.velocity_ki_a_per_rad * 10.0 * dt)
    a = min(1.0, 2 * math.pi * d.velocity_filter_hz * dt)
    loop.update(4.0, dt)
    assert loop.measured_velocity_rad_per_s == pytest.approx(a * 4.0)


def test_power_off_clears_current_and_integrator() -> None:
    loop = EposVelocityLoop(DriveParameters())
    loop.set_target(100.0)
    loop.update(0.0, 1e-3)
    loop.power_off()
    assert loop.update(0.0, 1e-3, powered=False) == 0.0
    assert loop.integral_a == 0.0
