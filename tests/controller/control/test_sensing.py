import math

import numpy as np
import pytest

from controller.control.drive_units import UNITS, DriveMeasurement
from controller.control.sensing import SpringCalibration, TorqueSensing
from controller.device.drive_io import DriveFeedback
from controller.errors import CalibrationError, ConfigurationError


def fb(motor: int, output: int, t: float = 0.0, fresh: bool = True) -> DriveMeasurement:
    """A TPDO set in counts, as the drive layer hands it to the sensing (SI)."""
    return UNITS.measurement(
        DriveFeedback(
            fresh=fresh,
            statusword=0x0637,
            motor_position_counts=motor,
            motor_velocity_rpm=0,
            output_position_counts=output,
            current_ma=250,
            timestamp_s=t,
        )
    )


def motor_counts_for(theta_ww: float) -> int:
    return round(theta_ww * 150 * 4096 / (2 * math.pi))


def test_angles_from_counts() -> None:
    s = TorqueSensing(SpringCalibration.published(3), 1000.0)
    out = s.update(fb(4096 * 150, 2000))
    assert out.motor_angle_rad == pytest.approx(2 * math.pi * 150)
    assert out.worm_wheel_angle_rad == pytest.approx(2 * math.pi)
    assert out.knee_angle_rad == pytest.approx(2 * math.pi)
    assert out.deflection_rad == pytest.approx(0.0, abs=1e-12)
    assert out.current_a == pytest.approx(0.25)


def test_a_calibration_made_with_the_knee_flexed_does_not_move_the_knee_zero() -> None:
    # Backlash centred with the knee at 45 deg (250 output counts) and the motor at its centre there.
    flexed_counts = 250
    motor_centre = 123_456
    cal = SpringCalibration(
        103.0, 106.0, motor_offset_counts=motor_centre, output_offset_counts=flexed_counts
    )
    s = TorqueSensing(cal, 1000.0)
    out = s.update(fb(motor_centre, flexed_counts))
    assert out.knee_angle_rad == pytest.approx(math.pi / 4)  # the knee's own angle, not 0
    assert out.deflection_rad == pytest.approx(0.0, abs=1e-12)  # the spring unloaded, as calibrated
    # Flex the worm wheel by 0.02 rad with the knee still: the spring deflects by exactly that.
    out = s.update(fb(motor_centre + motor_counts_for(0.02), flexed_counts))
    assert out.knee_angle_rad == pytest.approx(math.pi / 4)
    assert out.deflection_rad == pytest.approx(0.02, abs=1e-5)


def test_backlash_compensation_is_continuous_and_matches_regression_lines() -> None:
    cal = SpringCalibration.published(1)
    # Regression lines beyond 0.01 rad: tau = k (d -+ 0.0044).
    assert cal.torque_nm(0.05) == pytest.approx(85.0 * (0.05 - 0.0044))
    assert cal.torque_nm(-0.05) == pytest.approx(82.0 * (-0.05 + 0.0044))
    # Line from the origin meets the regression line at 0.01 rad.
    eps = 1e-9
    assert cal.torque_nm(0.01 - eps) == pytest.approx(cal.torque_nm(0.01 + eps), abs=1e-6)
    assert cal.torque_nm(-0.01 + eps) == pytest.approx(cal.torque_nm(-0.01 - eps), abs=1e-6)
    assert cal.torque_nm(0.005) == pytest.approx(85.0 * 0.005 * 0.0056 / 0.01)
    assert cal.torque_nm(0.0) == 0.0
    d = np.linspace(-0.03, 0.03, 601)
    tau = np.array([cal.torque_nm(float(x)) for x in d])
    assert np.all(np.diff(tau) > 0.0)  # monotonic


def test_torque_through_filter_converges_to_static_value() -> None:
    cal = SpringCalibration.published(3, motor_offset_counts=1000)
    s = TorqueSensing(cal, 200.0)
    out = s.update(fb(1000, 0))
    assert out.torque_nm == 0.0
    m = 1000 + motor_counts_for(0.05)
    outs = [s.update(fb(m, 0)) for _ in range(40)]
    theta_ww = 2 * math.pi * (m - 1000) / 4096 / 150
    expected = 106.0 * (theta_ww - 0.0044)
    assert outs[0].torque_raw_nm == pytest.approx(expected)
    assert outs[0].torque_nm < expected  # the filter lags
    assert outs[-1].torque_nm == pytest.approx(expected, rel=1e-4)


def test_butterworth_attenuates_at_cutoff_by_3_db() -> None:
    rate = 1000.0
    s = TorqueSensing(SpringCalibration(100.0, 100.0, backlash_rad=0.0), rate)
    f = 50.0
    amp = 0.02
    n = 2000
    ks = np.arange(n)
    raw, filt = [], []
    for k in ks:
        d = 0.05 + amp * math.sin(2 * math.pi * f * k / rate)
        o = s.update(fb(motor_counts_for(d), 0, k / rate))
        raw.append(o.torque_raw_nm)
        filt.append(o.torque_nm)
    raw_a = np.array(raw[1000:]) - np.mean(raw[1000:])
    filt_a = np.array(filt[1000:]) - np.mean(filt[1000:])
    ratio = np.std(filt_a) / np.std(raw_a)
    assert ratio == pytest.approx(1 / math.sqrt(2), abs=0.02)


def test_velocity_by_filtered_differentiation() -> None:
    rate = 500.0
    s = TorqueSensing(SpringCalibration.published(2), rate)
    w = 2.0  # rad/s knee speed
    outs = []
    for k in range(500):
        theta = w * k / rate
        outs.append(s.update(fb(motor_counts_for(theta), round(theta * 2000 / (2 * math.pi)), k / rate)))
    v = np.array([o.knee_velocity_rad_per_s for o in outs[250:]])
    assert np.mean(v) == pytest.approx(w, rel=0.01)


def test_bad_calibration_refused() -> None:
    with pytest.raises(CalibrationError, match="stiffness_extension_nm_per_rad"):
        SpringCalibration(math.nan, 100.0)
    with pytest.raises(CalibrationError, match="backlash_rad"):
        SpringCalibration(100.0, 100.0, backlash_rad=0.02)
    with pytest.raises(ConfigurationError, match="cutoff_hz"):
        TorqueSensing(SpringCalibration.published(1), 80.0)


def test_stale_feedback_does_not_read_as_a_stop() -> None:
    # Four sets in twenty missing (the drive link repeats the old counts, fresh=False). Measured:
    # slowest filtered estimate 1.72 rad/s with the hold, 1.34 rad/s if stale sets read as a stop.
    rate = 500.0
    s = TorqueSensing(SpringCalibration.published(2), rate)
    w = 2.0
    v = []
    last_fresh = 0
    for k in range(500):
        theta = w * k / rate
        fresh = k % 20 not in (1, 2, 3, 4)
        if fresh:
            last_fresh = k
        counts = round(w * last_fresh / rate * 2000 / (2 * math.pi))
        out = s.update(fb(motor_counts_for(theta), counts, k / rate, fresh=fresh))
        v.append(out.knee_velocity_rad_per_s)
    assert np.mean(v[250:]) == pytest.approx(w, rel=0.01)
    assert min(v[250:]) > 0.8 * w


def test_a_flexed_knee_at_start_up_does_not_read_as_a_jump() -> None:
    # Before the drive's first TPDO set the counts read 0 (not fresh); the knee rests flexed at
    # 0.5 rad. Unhandled, the estimate read 28 rad/s, beyond the 4 rad/s trip.
    s = TorqueSensing(SpringCalibration.published(3), 200.0)
    flexed = round(0.5 * 2000 / (2 * math.pi))
    outs = [s.update(fb(0, 0, 0.0, fresh=False))]
    outs += [s.update(fb(motor_counts_for(0.5), flexed, k / 200.0)) for k in range(1, 40)]
    assert max(abs(o.knee_velocity_rad_per_s) for o in outs) == 0.0
    assert outs[-1].torque_nm == pytest.approx(outs[1].torque_raw_nm, abs=0.05)
