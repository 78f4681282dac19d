"""Each procedure against the simulator's known truth (controller.plant ground truth)."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import pytest

from controller.control.sensing import SpringCalibration
from controller.errors import CalibrationError
from controller.identify.backlash import centre_backlash
from controller.identify.calibration_store import calibration_path, load_calibration, save_calibration
from controller.identify.frequency_response import torque_bandwidth
from controller.identify.lockstep_dut import LockstepDut, LockstepOptions
from controller.identify.motor_impedance import ImpedanceTestSpec, motor_impedance_test
from controller.identify.signals import ChirpSpec
from controller.identify.spring_calibration import SpringCalibrationSpec, calibrate_spring
from controller.plant.parameters import SpringParameters, default_parameters

OUTPUT_COUNT_RAD = 2.0 * math.pi / 2000


def _dut(
    spring: int = 3, backlash_rad: float = 0.0044, k_ext: float = 103.0, k_comp: float = 106.0
) -> LockstepDut:
    params = replace(default_parameters(spring), spring=SpringParameters(spring, k_ext, k_comp, backlash_rad))
    return LockstepDut(LockstepOptions(spring_number=spring), params=params)


@pytest.mark.parametrize("backlash_rad", [0.0044, 0.0070, 0.0020])
def test_backlash_within_one_output_count(backlash_rad: float) -> None:
    dut = _dut(backlash_rad=backlash_rad)
    messages: list[tuple[float, str]] = []
    est = centre_backlash(dut, progress=lambda f, m: messages.append((f, m)))
    assert abs(est.backlash_rad - backlash_rad) < OUTPUT_COUNT_RAD
    # left centred: the worm wheel sits inside the play, the spring carries no torque
    assert abs(dut.orthosis.true_spring_torque_nm) < 1e-9
    assert messages[0][0] == 0.0 and messages[-1][0] == 1.0
    assert all(0.0 <= f <= 1.0 for f, _ in messages)


@pytest.mark.parametrize(
    ("spring", "k_ext", "k_comp"), [(1, 82.0, 85.0), (3, 103.0, 106.0), (2, 120.0, 90.0)]
)
def test_spring_calibration_within_3_percent(
    spring: int, k_ext: float, k_comp: float, tmp_path: Path
) -> None:
    dut = _dut(spring, k_ext=k_ext, k_comp=k_comp, backlash_rad=0.005)
    b = centre_backlash(dut)
    result = calibrate_spring(
        dut,
        SpringCalibrationSpec(dwell_s=0.25, max_deflection_rad=0.06),
        motor_offset_counts=b.centre_motor_counts,
        output_offset_counts=b.output_counts_at_centre,
    )
    cal = result.calibration
    assert cal.stiffness_extension_nm_per_rad == pytest.approx(k_ext, rel=0.03)
    assert cal.stiffness_compression_nm_per_rad == pytest.approx(k_comp, rel=0.03)
    assert abs(cal.backlash_rad - 0.005) < OUTPUT_COUNT_RAD
    assert any(p.loading for p in result.points) and any(not p.loading for p in result.points)
    path = save_calibration(cal, tmp_path, spring, source="test")
    assert path == calibration_path(tmp_path, spring)
    assert load_calibration(tmp_path, spring) == cal


def test_stored_calibration_refuses_bad_fields(tmp_path: Path) -> None:
    save_calibration(SpringCalibration.published(3), tmp_path, 3)
    path = calibration_path(tmp_path, 3)
    content = json.loads(path.read_text())
    content["stiffness_extension_nm_per_rad"] = "stiff"
    path.write_text(json.dumps(content))
    with pytest.raises(CalibrationError, match="stiffness_extension_nm_per_rad"):
        load_calibration(tmp_path, 3)
    content["stiffness_extension_nm_per_rad"] = 103.0
    del content["backlash_rad"]
    path.write_text(json.dumps(content))
    with pytest.raises(CalibrationError, match="backlash_rad"):
        load_calibration(tmp_path, 3)
    with pytest.raises(CalibrationError, match="no calibration"):
        load_calibration(tmp_path, 2)


SHORT_CHIRP = ChirpSpec(amplitude=5.0, stop_hz=20.0, sweep_s=20.0, repetitions=2)


def test_torque_frf_on_the_simulator_is_coherent_and_reports_its_spread() -> None:
    run = torque_bandwidth(LockstepDut(LockstepOptions(spring_number=1)), SHORT_CHIRP)
    bw = run.bandwidth
    assert bw.coherence_ok, bw.warnings
    assert 1.0 < bw.bandwidth_hz < 20.0
    assert bw.lower_hz <= bw.bandwidth_hz <= bw.upper_hz
    assert len(bw.repetition_bandwidths_hz) == 2
    assert bw.reference_gain == pytest.approx(1.0, abs=0.05)  # the loop has an integrator


def test_noisy_torque_measurement_drops_coherence_and_the_tool_says_where() -> None:
    run = torque_bandwidth(
        LockstepDut(LockstepOptions(spring_number=1, measurement_noise_nm=2.0, seed=3)), SHORT_CHIRP
    )
    bw = run.bandwidth
    assert not bw.coherence_ok
    assert bw.low_coherence_bands_hz
    assert bw.warnings and "coherence below" in bw.warnings[0]


def test_motor_impedance_on_the_simulator_shows_a_damper() -> None:
    # CEP 2015 Fig. 18: with tau_d = 0 the device resists in proportion to the knee velocity.
    result = motor_impedance_test(LockstepDut(), ImpedanceTestSpec(speeds_rad_per_s=(0.5, 1.0, 2.0)))
    fit = result.fit
    assert fit.damping_nm_s_per_rad > 0.5
    assert fit.residual_rms_nm < 0.5 * float(abs(result.resistive_torque_nm).max())
