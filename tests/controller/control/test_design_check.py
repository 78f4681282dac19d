import math

import numpy as np
import pytest

from controller.control.design_check import DesignCheck, LoopPlant, check_loop, require_enable_allowed
from controller.control.published import PUBLISHED_K, RPM_PER_RAD_PER_S, actuator_model
from controller.control.statespace import DiscreteStateSpace
from controller.errors import ControlDesignError


def published(rate_hz: float, rpm_per_unit: float) -> DiscreteStateSpace:
    """The published K with its output in rad/s; `rpm_per_unit`: its number read as rpm per unit
    (60 / 2 pi: the physical rad/s; 1: the number sent as rpm)."""
    return DiscreteStateSpace.from_continuous_tf(
        np.array(PUBLISHED_K.num) * rpm_per_unit / RPM_PER_RAD_PER_S, PUBLISHED_K.den, 1 / rate_hz
    )


@pytest.mark.parametrize("spring", [1, 2, 3])
def test_published_k_on_ideal_plant_unstable_at_200hz_stable_at_1khz(spring: int) -> None:
    plant = LoopPlant(actuator_model(spring))
    slow = check_loop(published(200.0, RPM_PER_RAD_PER_S), plant, delay_samples=1, measurement_cutoff_hz=None)
    fast = check_loop(
        published(1000.0, RPM_PER_RAD_PER_S), plant, delay_samples=1, measurement_cutoff_hz=None
    )
    assert not slow.stable and slow.spectral_radius > 1.0
    assert "unstable" in slow.reason
    assert fast.stable, fast.reason
    assert fast.gain_margin_db > 6.0 and fast.phase_margin_deg > 40.0


def test_with_the_50hz_filter_spring_3_is_not_stable_even_at_1khz() -> None:
    # Measured: spectral radius 1.0044; the Butterworth's lag at the ~33 Hz crossover tips it over.
    check = check_loop(published(1000.0, RPM_PER_RAD_PER_S), LoopPlant(actuator_model(3)), delay_samples=1)
    assert not check.stable


@pytest.mark.parametrize(("spring", "low", "high"), [(1, 5.2, 5.9), (2, 6.2, 6.7), (3, 7.0, 7.8)])
def test_numeric_rpm_convention_at_200hz_gives_the_modelling_note_bandwidths(
    spring: int, low: float, high: float
) -> None:
    # Published K sent as rpm, 10-20 Hz first-order drive loop, 1 sample of delay, 50 Hz filter.
    k = published(200.0, 1.0)
    for inner in (10.0, 20.0):
        check = check_loop(k, LoopPlant(actuator_model(spring), inner), delay_samples=1)
        assert check.stable
        assert low <= check.bandwidth_hz <= high, check.bandwidth_hz
        assert check.gain_margin_db > 10.0 and check.phase_margin_deg > 45.0


def test_margins_of_a_textbook_loop() -> None:
    # Integrator plant k_s/(N s) (first-order drive loop very fast) with a P controller: the phase
    # margin is 90 deg minus the lag of the delay and of the ZOH at the crossover.
    rate = 1000.0
    ks, n = 105.0, 150.0
    wc = 2 * math.pi * 5.0
    kp = wc * n / ks  # rad/s per N m
    k = DiscreteStateSpace.gain(kp, 1 / rate)
    plant = LoopPlant(actuator_model(3), inner_loop_bandwidth_hz=5000.0)
    check = check_loop(k, plant, delay_samples=1, measurement_cutoff_hz=None)
    assert check.crossover_hz == pytest.approx(5.0, rel=0.01)
    lag_deg = math.degrees(wc * 1.5 / rate + wc / (2 * math.pi * 5000.0))
    assert check.phase_margin_deg == pytest.approx(90.0 - lag_deg, abs=0.2)
    # Phase crossover where w (1.5 T + 1/w_v) = pi/2; GM = 1/|L| there.
    assert check.gain_margin_db > 20.0


def test_gain_margin_predicts_instability() -> None:
    plant = LoopPlant(actuator_model(3), inner_loop_bandwidth_hz=15.0)
    base = published(200.0, 1.0)
    check = check_loop(base, plant)
    g = 10 ** (check.gain_margin_db / 20)
    below = check_loop(published(200.0, 0.97 * g), plant)
    above = check_loop(published(200.0, 1.03 * g), plant)
    assert below.stable and not above.stable


def test_require_enable_allowed() -> None:
    ok = DesignCheck(True, 10.0, 50.0, 5.0, "fine")
    require_enable_allowed(ok, 6.0, 30.0)
    with pytest.raises(ControlDesignError, match=r"phase margin 50\.0 deg below the minimum 60\.0"):
        require_enable_allowed(ok, 6.0, 60.0)
    with pytest.raises(ControlDesignError, match="gain margin"):
        require_enable_allowed(ok, 12.0, 30.0)
    bad = DesignCheck(False, 1.0, 1.0, 5.0, "closed loop unstable: |z| = 1.1")
    with pytest.raises(ControlDesignError, match="unstable"):
        require_enable_allowed(bad)
    nan = DesignCheck(True, math.nan, 50.0, 5.0, "odd")
    with pytest.raises(ControlDesignError):
        require_enable_allowed(nan)


def test_bad_arguments() -> None:
    with pytest.raises(ControlDesignError, match="delay_samples"):
        check_loop(published(200.0, 1.0), LoopPlant(actuator_model(3)), delay_samples=-1)
    with pytest.raises(ControlDesignError, match="inner_loop_bandwidth_hz"):
        check_loop(published(200.0, 1.0), LoopPlant(actuator_model(3), inner_loop_bandwidth_hz=0.0))
