import math

import numpy as np
import pytest
from scipy import signal

from controller.errors import CalibrationError, ConfigurationError
from controller.sim.experiments import chirp_reference, h1_estimate, minus_3db_bandwidth_hz, sine_reference


def test_chirp_sweeps_up_and_down_without_phase_jumps() -> None:
    tau = chirp_reference()
    fs = 2000.0
    t = np.arange(0, 40.0, 1 / fs)
    x = np.array([tau(float(v)) for v in t])
    assert np.max(np.abs(x)) == pytest.approx(5.0, abs=1e-3)
    # Continuity: consecutive samples differ by at most amplitude x 2 pi f_max / fs.
    assert np.max(np.abs(np.diff(x))) <= 5.0 * 2 * math.pi * 20.0 / fs * 1.01
    # Instantaneous frequency at 5 s (rising) and 15 s (falling) is 10 Hz: count zero crossings.
    for centre in (5.0, 15.0, 25.0):
        sl = (t > centre - 0.5) & (t < centre + 0.5)
        crossings = np.count_nonzero(np.diff(np.signbit(x[sl])))
        assert crossings == pytest.approx(20, abs=2)


def test_h1_and_bandwidth_of_a_known_filter() -> None:
    fs = 200.0
    b, a = signal.butter(2, 8.0, fs=fs)  # -3 dB at 8 Hz by construction
    tau = chirp_reference()
    x = np.array([tau(k / fs) for k in range(int(80 * fs))])
    rng = np.random.default_rng(1)
    y = signal.lfilter(b, a, x) + 0.01 * rng.standard_normal(x.size)
    f, h1, coh = h1_estimate(x, y, fs, 2000)
    keep = f <= 20.0
    bw = minus_3db_bandwidth_hz(f[keep], h1[keep], coh[keep])
    assert bw == pytest.approx(8.0, rel=0.03)


def test_single_leaky_bin_is_not_the_bandwidth() -> None:
    f = np.linspace(0, 20, 201)
    h = 1.0 / (1.0 + 1j * f / 9.0)
    h = h.astype(np.complex128)
    h[12] = 0.5  # one bad bin at 1.2 Hz
    assert minus_3db_bandwidth_hz(f, h) == pytest.approx(9.0, rel=0.02)
    coh = np.ones_like(f)
    coh[12] = 0.3
    assert minus_3db_bandwidth_hz(f, h, coh) == pytest.approx(9.0, rel=0.02)


def test_no_crossing_is_an_error() -> None:
    f = np.linspace(0, 20, 201)
    with pytest.raises(CalibrationError, match="-3 dB"):
        minus_3db_bandwidth_hz(f, np.ones_like(f, dtype=np.complex128))


def test_bad_references_refused() -> None:
    with pytest.raises(ConfigurationError, match="chirp"):
        chirp_reference(max_hz=0.0)
    with pytest.raises(ConfigurationError, match="sine"):
        sine_reference(frequency_hz=float("nan"))
