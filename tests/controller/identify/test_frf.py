from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import optimize, signal

from controller.errors import CalibrationError, ConfigurationError
from controller.identify.frf import (
    FrfEstimator,
    against_derivative,
    bandwidth_3db,
    check_coherence,
    estimate_frf,
    measure_bandwidth,
)
from controller.identify.signals import ChirpSpec

FS = 200.0


def _second_order(fn_hz: float, zeta: float) -> signal.dlti:
    wn = 2.0 * math.pi * fn_hz
    num, den, _ = signal.cont2discrete(
        ([wn * wn], [1.0, 2.0 * zeta * wn, wn * wn]), 1.0 / FS, method="bilinear"
    )
    return signal.dlti(np.ravel(num), den, dt=1.0 / FS)


def _true_bandwidth_hz(system: signal.dlti) -> float:
    def excess_db(f: float) -> float:
        _, h = signal.dfreqresp(system, [2.0 * math.pi * f / FS])
        return 20.0 * math.log10(abs(complex(h[0]))) + 3.0103

    return float(optimize.brentq(excess_db, 0.5, 0.45 * FS))


def _run(system: signal.dlti, x: np.ndarray) -> np.ndarray:
    _, y = signal.dlsim(system, x)
    return np.ravel(y)


def test_chirp_is_continuous_and_spans_the_band() -> None:
    spec = ChirpSpec()
    x = spec.samples(FS)
    assert x.size == round(spec.duration_s * FS)
    assert abs(x[0]) < 1e-9
    assert np.max(np.abs(x)) == pytest.approx(5.0, rel=1e-3)
    # no jump where the up sweep turns into the down sweep (20 Hz at 200 Hz moves < 0.65 x amplitude a step)
    assert np.max(np.abs(np.diff(x))) < 5.0 * 2.0 * math.pi * 20.0 / FS * 1.01


def test_chirp_refuses_bad_fields() -> None:
    with pytest.raises(ConfigurationError, match="amplitude"):
        ChirpSpec(amplitude=float("nan"))
    with pytest.raises(ConfigurationError, match="stop_hz"):
        ChirpSpec(stop_hz=50.0).samples(FS)


@pytest.mark.parametrize(("fn_hz", "zeta"), [(7.0, 0.7), (9.6, 0.5), (4.0, 1.0)])
def test_bandwidth_of_a_known_system_within_5_percent(fn_hz: float, zeta: float) -> None:
    system = _second_order(fn_hz, zeta)
    spec = ChirpSpec()
    x = spec.samples(FS)
    frf, bw = measure_bandwidth(x, _run(system, x), FS, repetitions=spec.repetitions, max_hz=19.0)
    truth = _true_bandwidth_hz(system)
    assert bw.bandwidth_hz == pytest.approx(truth, rel=0.05)
    assert bw.coherence_ok
    assert bw.lower_hz <= bw.bandwidth_hz <= bw.upper_hz
    assert len(bw.repetition_bandwidths_hz) == 4
    for rep in bw.repetition_bandwidths_hz:
        assert rep == pytest.approx(truth, rel=0.05)
    # H1 matches the analytic response over the well excited band
    band = (frf.frequency_hz > 2.0) & (frf.frequency_hz < 15.0)
    _, h = signal.dfreqresp(system, 2.0 * math.pi * frf.frequency_hz[band] / FS)
    assert np.max(np.abs(frf.h1[band] - h) / np.abs(h)) < 0.05


def test_noise_on_the_output_lowers_coherence_and_the_tool_says_where() -> None:
    system = _second_order(6.0, 0.7)
    x = ChirpSpec().samples(FS)
    rng = np.random.default_rng(7)
    y = _run(system, x) + rng.normal(0.0, 1.5, x.size)
    frf, bw = measure_bandwidth(x, y, FS, repetitions=4, max_hz=19.0)
    assert not bw.coherence_ok
    assert bw.low_coherence_bands_hz, "the band of low coherence is reported"
    assert any("coherence below" in w for w in bw.warnings)
    # noise widens the coherence-based bounds
    clean = bandwidth_3db(estimate_frf(x, _run(system, x), FS, segment_s=20.0), max_hz=19.0)
    assert bw.uncertainty_hz > clean.uncertainty_hz
    # H1 stays unbiased by output noise, H2 is biased upward (Bendat & Piersol)
    high = (frf.frequency_hz > 12.0) & (frf.frequency_hz < 18.0)
    assert np.mean(frf.gain(FrfEstimator.H2)[high]) > np.mean(frf.gain(FrfEstimator.H1)[high])
    check = check_coherence(frf, (0.2, 19.0))
    assert not check.ok and check.minimum < 0.9


def test_no_crossing_is_a_calibration_error() -> None:
    x = ChirpSpec(stop_hz=2.0).samples(FS)
    system = _second_order(30.0, 0.7)
    with pytest.raises(CalibrationError, match="within 3 dB"):
        bandwidth_3db(estimate_frf(x, _run(system, x), FS), max_hz=2.0)


def test_estimate_refuses_bad_records() -> None:
    x = np.zeros(1000)
    with pytest.raises(ConfigurationError, match="response"):
        estimate_frf(x, np.zeros(999), FS)
    with pytest.raises(ConfigurationError, match="non-finite"):
        estimate_frf(np.full(1000, np.nan), x, FS)
    with pytest.raises(ConfigurationError, match="segment_s"):
        estimate_frf(x, x, FS, segment_s=100.0)
    with pytest.raises(CalibrationError, match="constant"):
        estimate_frf(x, x, FS, segment_s=1.0)


def test_response_to_the_derivative_is_h_over_jw_with_the_same_coherence() -> None:
    # y = k * dx/dt (a damper), estimated from x itself: H / (jw) must give k at every bin.
    x = ChirpSpec(amplitude=0.05, start_hz=0.2, stop_hz=8.0, sweep_s=20.0, repetitions=2).samples(FS)
    y = 7.0 * np.gradient(x, 1.0 / FS)
    frf = estimate_frf(x, y, FS, segment_s=10.0)
    damper = against_derivative(frf)
    band = (frf.frequency_hz > 2.0) & (frf.frequency_hz < 5.0)
    # np.gradient is a central difference: |H| = 7 sin(wT)/(wT), within 0.5 % up to 5 Hz at 200 Hz;
    # the Welch estimate of a swept sine adds about 1 % near 2 Hz.
    assert np.abs(damper.h1[band]) == pytest.approx(7.0, rel=2e-2)
    assert np.all(np.abs(np.angle(damper.h1[band])) < 0.02)
    assert damper.coherence is frf.coherence


def test_coherence_can_be_checked_from_the_reference_band_only() -> None:
    # A sweep that starts at 0.5 Hz leaves the bins below it unexcited (coherence near 0): the
    # check from the lowest bin fails; from the reference band (0.5-1 Hz) it passes.
    x = ChirpSpec(amplitude=1.0, start_hz=1.0, stop_hz=10.0, sweep_s=20.0, repetitions=4).samples(FS)
    rng = np.random.default_rng(3)
    y = _run(_second_order(4.0, 0.7), x) + rng.normal(0.0, 0.1, x.size)
    kw = {"repetitions": 4, "reference_band_hz": (1.2, 1.6)}
    _, whole = measure_bandwidth(x, y, FS, **kw)  # type: ignore[arg-type]
    _, from_ref = measure_bandwidth(x, y, FS, coherence_from_reference=True, **kw)  # type: ignore[arg-type]
    assert not whole.coherence_ok
    assert from_ref.coherence_ok, from_ref.warnings
    assert from_ref.bandwidth_hz == whole.bandwidth_hz
