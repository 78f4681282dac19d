from __future__ import annotations

import numpy as np
import pytest

from controller.errors import CalibrationError, ConfigurationError
from controller.identify.backlash import estimate_backlash, worm_wheel_rad_to_motor_counts
from controller.identify.motor_impedance import fit_motor_impedance
from controller.identify.spring_calibration import SpringPoint, fit_spring


def test_impedance_fit_recovers_known_coefficients() -> None:
    rng = np.random.default_rng(1)
    w = np.concatenate([rng.uniform(-3, -0.1, 200), rng.uniform(0.1, 3, 200)])
    tau = -1.509 + 0.9572 * np.sign(w) + 0.1414 * w + rng.normal(0, 1e-3, w.size)  # Kong 2009 Table III, none
    fit = fit_motor_impedance(w, tau)
    assert fit.bias_nm == pytest.approx(-1.509, abs=1e-3)
    assert fit.friction_nm == pytest.approx(0.9572, abs=1e-3)
    assert fit.damping_nm_s_per_rad == pytest.approx(0.1414, abs=1e-3)
    with pytest.raises(CalibrationError, match="two points each way"):
        fit_motor_impedance(np.abs(w), tau)
    with pytest.raises(ConfigurationError, match="non-finite"):
        fit_motor_impedance(np.full(4, np.nan), np.zeros(4))


def test_spring_regression_finds_stiffness_and_play() -> None:
    b, offset = 0.0044, 0.001
    points = []
    for d in np.linspace(-0.08, 0.08, 81):
        e = d - offset
        tau = 106.0 * (e - b) if e > b else 103.0 * (e + b) if e < -b else 0.0
        points.append(SpringPoint(float(d), tau, bool(d > 0)))
        points.append(SpringPoint(float(d), tau, bool(d <= 0)))
    fit = fit_spring(points)
    assert fit.compression.stiffness_nm_per_rad == pytest.approx(106.0)
    assert fit.extension.stiffness_nm_per_rad == pytest.approx(103.0)
    assert fit.backlash_rad == pytest.approx(b)
    assert fit.centre_offset_rad == pytest.approx(offset)


def test_backlash_estimate_from_contacts() -> None:
    play, res = 0.0044, 2 * np.pi / 2000
    up = round(worm_wheel_rad_to_motor_counts(play + res))
    down = round(worm_wheel_rad_to_motor_counts(-play - res))
    half, centre = estimate_backlash(up, down)
    assert half == pytest.approx(play, abs=1e-4)
    assert centre == pytest.approx(0.0, abs=1.0)
    with pytest.raises(CalibrationError, match="preloaded"):
        estimate_backlash(100, 200)
