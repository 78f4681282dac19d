"""Synthesis of the CEP 2015 sec. 4.3 controller; regenerates hinf_design.json and compares."""

import json

import numpy as np
import pytest

from controller.control import hinf
from controller.control.design_check import LoopPlant, check_loop
from controller.control.hinf_store import DESIGN_FILE, load_design, load_designs
from controller.control.published import PUBLISHED_GAMMA, actuator_model
from controller.control.statespace import DiscreteStateSpace
from controller.errors import ConfigurationError, ControlDesignError


@pytest.fixture(scope="module")
def design3() -> hinf.HinfDesign:
    # One synthesis (spring 3) keeps the test short; regenerate_design_file() redoes all three and
    # the stored springs 1 and 2 are checked below through their loops and gamma ordering.
    return hinf.synthesise(105.0)


def test_cached_file_matches_a_fresh_synthesis(design3: hinf.HinfDesign) -> None:
    stored = load_designs()
    assert sorted(stored) == [1, 2, 3]
    freqs = np.logspace(-2, 3, 200)
    for n, d in {3: design3}.items():
        assert stored[n].gamma == pytest.approx(d.gamma, rel=1e-6)
        assert stored[n].stiffness_nm_per_rad == actuator_model(n).stiffness_nm_per_rad
        # Compare responses, not matrices: a realisation is only unique up to a similarity transform.
        fresh = hinf.controller_response(d.controller, freqs)
        cached = hinf.controller_response(stored[n], freqs)
        assert np.max(np.abs(fresh - cached) / np.abs(fresh)) < 1e-6
    content = hinf.design_file_content({3: design3})
    on_disk = json.loads(DESIGN_FILE.read_text())
    assert on_disk["weights"] == content["weights"]


def test_gamma_is_below_one_and_reported_beside_the_paper(design3: hinf.HinfDesign) -> None:
    # Measured: 0.0737 / 0.0712 / 0.0689 for springs 1 / 2 / 3; CEP 2015 reports 0.137.
    gammas = [load_design(n).gamma for n in (1, 2, 3)]
    assert all(0.05 < g < 0.1 for g in gammas)
    assert gammas[0] > gammas[1] > gammas[2]
    assert PUBLISHED_GAMMA == 0.137
    # The achieved norm on the true plant (integrator at s = 0) equals gamma: the shift is harmless.
    f = np.logspace(-3, 4, 4000)
    d = design3
    peak = hinf.mixed_sensitivity_peak(hinf.controller_response(d.controller, f), 105.0, f)
    assert peak == pytest.approx(d.gamma, rel=1e-3)


def test_fast_pole_is_residualised(design3: hinf.HinfDesign) -> None:
    assert design3.full_order == 5
    assert all(abs(p) > 1e8 for p in design3.residualised_poles_rad_per_s)
    for n in (1, 2, 3):
        c = load_design(n)
        assert c.order == 4
        poles = np.linalg.eigvals(np.array(c.A))
        assert np.all(poles.real < 0) and np.all(np.abs(poles) < 1e5)


def test_synthesised_k_is_close_to_the_published_k_in_the_crossover_band() -> None:
    # Measured for spring 3 (105 N m/rad): |K_synth/K_pub| = +2.5 to +2.8 dB and 3-12 deg from
    # 1 to 50 Hz. The K of ICAR eq. 14 was synthesised by the authors from the same weights; a
    # band of +-4 dB and +-15 deg from 1 to 50 Hz is what we claim to reproduce. Below 1 Hz the
    # phase differs by up to about 50 deg near the W_e corner (0.72 rad/s), where the published
    # K's low-frequency pole/zero pair (-0.70 / -0.84 rad/s) differs from ours.
    cmp = hinf.compare_with_published(load_design(3), [1.0, 5.0, 10.0, 20.0, 50.0])
    assert all(-1.0 < m < 4.0 for m in cmp.magnitude_difference_db)
    assert cmp.max_abs_phase_difference_deg < 15.0
    assert cmp.magnitude_difference_db[2] == pytest.approx(2.56, abs=0.3)


def test_synthesised_loop_on_eq14_plant_is_stable_at_1khz() -> None:
    for n in (1, 2, 3):
        s = load_design(n)
        k = DiscreteStateSpace.from_continuous_ss(s.A, s.B, np.array(s.C), s.D, 0.001)  # rad/s out
        check = check_loop(k, LoopPlant(actuator_model(n)), delay_samples=1, measurement_cutoff_hz=None)
        assert check.stable, check.reason
        # Measured: GM 8.1-8.6 dB, PM 50-52 deg at 45-48 Hz.
        assert check.gain_margin_db > 6.0
        assert check.phase_margin_deg > 40.0


def test_bad_design_inputs() -> None:
    with pytest.raises(ControlDesignError, match="integrator_shift_rad_per_s"):
        hinf.shifted_plant(105.0, 0.0)
    with pytest.raises(ConfigurationError, match="spring=7"):
        load_design(7)
