"""`genu reproduce`: every figure of the issue's list is a job, a sweep whose coherence is too low
fails the command, and short checks of the stored parameter set on a few of its figures."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.control.hinf import compare_with_published, published_response
from controller.control.hinf_store import load_design
from controller.identify import reproduce
from controller.identify.experiments import sine_tracking
from controller.identify.plant_fit import with_drive
from controller.identify.reproduce_design import (
    FEM_STIFFNESS_SPRING_1,
    K_COMPARISON_HZ,
    W_E_CORNER_RAD_PER_S,
    gamma_rows,
    k_rows,
    per_spring_design,
)
from controller.identify.reproduce_impedance import (
    DAMPING_GAINS_NM_S_PER_RAD,
    PAPER_STIFFNESS_BANDWIDTH_HZ,
    STIFFNESS_GAINS_NM_PER_RAD,
    damping_job,
    stiffness_job,
)
from controller.identify.reproduce_rows import JobResult, Row


def test_every_table_5_and_fig_16_setting_is_a_job() -> None:
    jobs = set(reproduce.JOBS)
    for spring in (1, 2, 3):
        for kv in STIFFNESS_GAINS_NM_PER_RAD:
            assert ("_job_stiffness", (spring, kv)) in jobs
            assert kv in PAPER_STIFFNESS_BANDWIDTH_HZ[spring]
    for bv in DAMPING_GAINS_NM_S_PER_RAD:
        assert ("_job_damping", (bv,)) in jobs
    assert ("_job_design", ()) in jobs


def test_a_sweep_with_too_low_coherence_fails_the_command(
    monkeypatch: pytest.MonkeyPatch, tmp_path: object, capsys: pytest.CaptureFixture[str]
) -> None:
    good = Row("a", "p", 1.0, 1.1, "Hz", "coherence ok", True)
    bad = Row("b", "p", 1.0, 3.0, "Hz", "COHERENCE TOO LOW: 0.5-0.6 Hz", False)
    plain = Row("c", "p", 2.0, 2.0, "")
    monkeypatch.setattr(reproduce, "run_all", lambda workers: [JobResult((good, bad, plain))])
    code = reproduce.main(["--no-plots", "--out", str(tmp_path)])
    out, err = capsys.readouterr()
    assert code == 1
    assert "b: COHERENCE TOO LOW" in err and "| **too low** |" in out
    assert "2 of 3 paper figures within 15 %" in out
    monkeypatch.setattr(reproduce, "run_all", lambda workers: [JobResult((good, plain))])
    assert reproduce.main(["--no-plots", "--out", str(tmp_path)]) == 0


def test_gamma_under_both_wu_conventions() -> None:
    gammas = gamma_rows()
    assert [round(r.genu_value, 3) for r in gammas] == [0.069, 0.455]  # paper 0.137: between the two
    assert "CEP" in gammas[0].experiment and "ICAR" in gammas[1].experiment


def test_k_compared_from_0_01_hz() -> None:
    # The controller's design (hinf_design.json: integrator at -0.01 rad/s) is 19 dB low at 0.01 Hz;
    # with the integrator at the W_e corner and k_s = 150 the synthesis gives the published K
    # within 0.7 dB from 0.01 Hz up.
    ours = compare_with_published(load_design(3), K_COMPARISON_HZ)
    assert ours.magnitude_difference_db[0] == pytest.approx(-19.3, abs=0.3)
    corner = k_rows("corner", FEM_STIFFNESS_SPRING_1, W_E_CORNER_RAD_PER_S)
    assert [r.experiment.split(" at ")[1].split(" Hz")[0] for r in corner] == ["0.01", "0.1", "1", "10"]
    assert all(r.ratio is not None and abs(r.ratio - 1.0) < 0.08 for r in corner)


def test_stored_set_on_spring_3_stiffness_at_low_gain() -> None:
    # Table 5, spring 3, k_v 10 and 30 (0.4 / 1.3 Hz): within 15 %, and the sweep passes coherence.
    for kv in (10.0, 30.0):
        (row,) = stiffness_job(3, kv).rows
        assert row.coherence_ok, row.note
        assert row.within_15_percent, (kv, row.genu_value)
        assert "|T_k|" in row.note


def test_stored_set_on_damping_misses_fig_16_and_says_so() -> None:
    # docs/plant-calibration.md: b_v = 10 gives about 5 Hz (paper 3) and about 4.3 N m s/rad of
    # intrinsic damping (paper 3). The damping is read over a band whose coherence passes; the
    # bandwidth's sweep fails the check at the crossing, which the drive's current limit sets.
    bandwidth, intrinsic = damping_job(10.0).rows
    assert bandwidth.ratio is not None and bandwidth.ratio > 1.3
    assert intrinsic.ratio is not None and intrinsic.ratio > 1.2
    assert intrinsic.coherence_ok is True, intrinsic.note
    assert bandwidth.coherence_ok is False and "COHERENCE TOO LOW" in bandwidth.note
    no_limit = with_drive({"peak_current_a": 100.0, "continuous_current_a": 100.0})
    unlimited, _ = damping_job(10.0, no_limit).rows
    assert unlimited.coherence_ok is True, unlimited.note
    assert unlimited.genu_value > 1.2 * bandwidth.genu_value


def test_hypothesis_rows_are_shown_but_not_counted() -> None:
    met = Row("a", "p", 1.0, 1.0, "")
    other_k = Row("b", "p", 1.0, 1.0, "", hypothesis=True)
    missed = Row("c", "p", 1.0, 2.0, "")
    assert reproduce.summary([met, other_k, missed]) == (
        "1 of 2 paper figures within 15 % (50 %); hypothesis rows: 1 of 1 paper figures within 15 % (100 %)"
    )
    assert "b *(hypothesis)*" in reproduce.markdown_table([other_k])


def test_intrinsic_damping_is_set_by_k_not_by_the_drive() -> None:
    # docs/plant-calibration.md: where the velocity loop follows, the device's own damping is
    # N (60/2 pi) / |K(jw)|, 4.3 N m s/rad over 0.5-3 Hz with ICAR eq. 14, whatever the drive: a
    # soft and a stiff EPOS loop give the same, and neither the paper's 3.
    expected = 150.0 * 60.0 / (2.0 * math.pi) / abs(complex(published_response([0.75])[0]))
    stiff = with_drive({"velocity_kp_a_per_rad_s": 0.1, "velocity_ki_a_per_rad": 20.0})
    soft_b = damping_job(10.0).rows[1].genu_value
    stiff_b = damping_job(10.0, stiff).rows[1].genu_value
    assert expected == pytest.approx(4.32, abs=0.01)
    assert soft_b == pytest.approx(stiff_b, rel=0.05)
    assert soft_b == pytest.approx(expected, rel=0.1) and min(soft_b, stiff_b) > 3.6


def test_one_k_per_spring_meets_the_intrinsic_damping_and_the_held_leg() -> None:
    # K_3 synthesised for spring 3's measured 105 N m/rad (integrator at the W_e corner) is about
    # 1.3x the printed K: the device's damping comes to the paper's 3 and Fig. 19a to its 0.1.
    (_, intrinsic) = damping_job(10.0, per_spring_k=True).rows
    assert intrinsic.hypothesis and intrinsic.ratio == pytest.approx(1.0, abs=0.1)
    held = sine_tracking(3, leg_held=True, stored_controller=per_spring_design(3)).rms_error_nm
    assert held == pytest.approx(0.1, rel=0.1)


def test_table_5_spread_needs_a_damping_that_changes_with_the_spring() -> None:
    # docs/plant-calibration.md: Table 5 at k_v 10 reads f = k_v / (2 pi b) with b 2.65 N m s/rad
    # for spring 1 and 3.98 for spring 3. With one K the device's own damping is N (60/2 pi) / |K|
    # whatever the spring, so the springs cross together, at that b; one K per spring spreads them
    # the paper's way (spring 1 fastest).
    paper = PAPER_STIFFNESS_BANDWIDTH_HZ
    one_k = [stiffness_job(s, 10.0).rows[0].genu_value for s in (1, 3)]
    per_spring = [stiffness_job(s, 10.0, per_spring_k=True).rows[0].genu_value for s in (1, 3)]
    # The linear reading: T_k = k_v + j w N (60/2 pi) / K(j w), and where it leaves +3 dB.
    f = np.linspace(0.05, 1.0, 2000)
    t_k = 10.0 + 1j * 2.0 * math.pi * f * 150.0 * 60.0 / (2.0 * math.pi) / published_response(f)
    linear = float(f[np.argmax(np.abs(t_k) > 10.0 * math.sqrt(2.0))])
    assert one_k[0] == pytest.approx(one_k[1], rel=0.03)
    assert one_k[1] == pytest.approx(linear, rel=0.1)
    assert one_k[0] / one_k[1] < 0.5 * (paper[1][10.0] / paper[3][10.0] - 1.0) + 1.0
    assert per_spring[0] > 1.1 * per_spring[1]
