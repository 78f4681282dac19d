"""Frequency response estimation: H1, H2, coherence and the -3 dB bandwidth with its uncertainty.

The estimators are those of CEP 2015 sec. 4.3.1 (after Maia & Silva 1997): H1 = S_xy / S_xx assumes
noise on the output, H2 = S_yy / S_yx noise on the input, and the ordinary coherence
gamma^2 = |S_xy|^2 / (S_xx S_yy) = H1 / H2 lies in [0, 1]. Spectra are Welch averages
(scipy.signal.csd, welch, coherence) over Hann-windowed, 50 % overlapped segments.

Uncertainty of the bandwidth, two ways:
- coherence-based: the normalised random error of |H| (Bendat & Piersol, Random Data, 4th ed.,
  eq. 9.90) is eps(f) = sqrt(1 - gamma^2) / (|gamma| sqrt(2 n_d)), with n_d the effective number of
  independent averages (Welch 1967: 50 % overlapped Hann segments count K / (1 + 2 c^2), c = 0.167).
  The -3 dB crossings of |H| (1 + 2 eps) and |H| (1 - 2 eps) bound the bandwidth at about 95 %.
- repetition spread: the chirp of CEP 2015 is repeated four times; the bandwidth is estimated on each
  repetition alone and the sample standard deviation of those estimates is reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
import numpy.typing as npt
from scipy import signal

from controller.errors import CalibrationError, ConfigurationError

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]

_HALF_POWER = 1.0 / math.sqrt(2.0)
#: Correlation of 50 %-overlapped Hann segments (Welch 1967), for the effective number of averages.
_HANN_HALF_OVERLAP_CORRELATION = 0.167
DEFAULT_COHERENCE_THRESHOLD = 0.9
_PERSIST_BINS = 3
#: A coherence dip narrower than this many bins is listed but does not fail the check.
_MIN_LOW_BAND_BINS = 2


class FrfEstimator(StrEnum):
    H1 = "h1"  # noise on the output (the measured torque): the default
    H2 = "h2"  # noise on the input


@dataclass(frozen=True, slots=True)
class FrequencyResponse:
    """An estimated frequency response; arrays share `frequency_hz` (DC bin excluded)."""

    frequency_hz: FloatArray
    h1: ComplexArray
    h2: ComplexArray
    coherence: FloatArray
    averages: float  # effective number of independent averages n_d
    sample_rate_hz: float

    def response(self, estimator: FrfEstimator = FrfEstimator.H1) -> ComplexArray:
        return self.h1 if estimator is FrfEstimator.H1 else self.h2

    def gain(self, estimator: FrfEstimator = FrfEstimator.H1) -> FloatArray:
        return np.abs(self.response(estimator))

    def magnitude_db(self, estimator: FrfEstimator = FrfEstimator.H1) -> FloatArray:
        return np.asarray(20.0 * np.log10(np.maximum(self.gain(estimator), 1e-300)), dtype=np.float64)

    def phase_deg(self, estimator: FrfEstimator = FrfEstimator.H1) -> FloatArray:
        return np.asarray(np.degrees(np.unwrap(np.angle(self.response(estimator)))), dtype=np.float64)

    def gain_relative_error(self) -> FloatArray:
        """Normalised random error of |H| per bin (Bendat & Piersol eq. 9.90)."""
        g = np.sqrt(np.clip(self.coherence, 1e-12, 1.0))
        return np.asarray(np.sqrt(1.0 - g**2) / (g * math.sqrt(2.0 * self.averages)), dtype=np.float64)


def _as_signal(name: str, values: npt.ArrayLike) -> FloatArray:
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 1:
        raise ConfigurationError(f"{name}: must be one-dimensional, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigurationError(f"{name}: contains non-finite samples")
    return arr


def estimate_frf(
    excitation: npt.ArrayLike,
    response: npt.ArrayLike,
    sample_rate_hz: float,
    *,
    segment_s: float = 10.0,
    overlap: float = 0.5,
    window: str = "hann",
) -> FrequencyResponse:
    """H1, H2 and coherence from an input record and an output record (CEP 2015 sec. 4.3.1).

    `segment_s` sets the resolution (1 / segment_s Hz); it must not exceed the record. A segment of
    exactly one sweep of a repeated chirp averages sweeps without leakage worth speaking of.
    """
    x = _as_signal("excitation", excitation)
    y = _as_signal("response", response)
    if x.shape != y.shape:
        raise ConfigurationError(f"response: {y.size} samples, excitation has {x.size}")
    if not (math.isfinite(sample_rate_hz) and sample_rate_hz > 0.0):
        raise ConfigurationError(f"sample_rate_hz={sample_rate_hz}: must be finite and > 0")
    if not (0.0 <= overlap < 1.0):
        raise ConfigurationError(f"overlap={overlap}: must lie in [0, 1)")
    nperseg = round(segment_s * sample_rate_hz) if math.isfinite(segment_s) else 0
    if not 8 <= nperseg <= x.size:
        raise ConfigurationError(
            f"segment_s={segment_s}: must give between 8 samples and the record length "
            f"({x.size / sample_rate_hz:.3g} s)"
        )
    if float(np.std(x)) == 0.0:
        raise CalibrationError("excitation is constant: nothing to identify")
    noverlap = round(overlap * nperseg)
    kw = {
        "fs": sample_rate_hz,
        "window": window,
        "nperseg": nperseg,
        "noverlap": noverlap,
        "detrend": "constant",
    }
    f, pxx = signal.welch(x, **kw)
    _, pyy = signal.welch(y, **kw)
    _, pxy = signal.csd(x, y, **kw)  # conj(X) Y averaged
    _, cxy = signal.coherence(x, y, **kw)
    keep = (f > 0.0) & (pxx > 0.0)
    h1 = pxy[keep] / pxx[keep]
    with np.errstate(divide="ignore", invalid="ignore"):
        h2 = np.where(np.abs(pxy[keep]) > 0.0, pyy[keep] / np.conj(pxy[keep]), np.inf + 0j)
    step = nperseg - noverlap
    segments = 1 + (x.size - nperseg) // step
    c = _HANN_HALF_OVERLAP_CORRELATION if noverlap > 0 and window == "hann" else 0.0
    averages = segments / (1.0 + 2.0 * c * c) if segments > 1 else 1.0
    return FrequencyResponse(
        frequency_hz=np.asarray(f[keep], dtype=np.float64),
        h1=np.asarray(h1, dtype=np.complex128),
        h2=np.asarray(h2, dtype=np.complex128),
        coherence=np.asarray(np.clip(cxy[keep], 0.0, 1.0), dtype=np.float64),
        averages=float(averages),
        sample_rate_hz=float(sample_rate_hz),
    )


@dataclass(frozen=True, slots=True)
class CoherenceCheck:
    ok: bool
    threshold: float
    minimum: float
    # Contiguous bands where coherence < threshold; the check fails on any band of two bins or more.
    low_bands_hz: tuple[tuple[float, float], ...]

    def describe(self) -> str:
        if not self.low_bands_hz:
            return f"coherence >= {self.threshold:.2f} over the band"
        bands = ", ".join(f"{lo:.2f}-{hi:.2f} Hz" for lo, hi in self.low_bands_hz)
        return f"coherence below {self.threshold:.2f} (min {self.minimum:.2f}) in {bands}"


def check_coherence(
    frf: FrequencyResponse, band_hz: tuple[float, float], threshold: float = DEFAULT_COHERENCE_THRESHOLD
) -> CoherenceCheck:
    """Is the estimate trustworthy over `band_hz`? Lists the contiguous bands where it is not."""
    if not 0.0 < threshold < 1.0:
        raise ConfigurationError(f"threshold={threshold}: must lie in (0, 1)")
    lo, hi = band_hz
    mask = (frf.frequency_hz >= lo) & (frf.frequency_hz <= hi)
    if not np.any(mask):
        raise ConfigurationError(f"band_hz={band_hz}: contains no frequency bin of the estimate")
    f = frf.frequency_hz[mask]
    low = frf.coherence[mask] < threshold
    bands: list[tuple[float, float]] = []
    start: float | None = None
    for i, is_low in enumerate(low):
        if is_low and start is None:
            start = float(f[i])
        if not is_low and start is not None:
            bands.append((start, float(f[i - 1])))
            start = None
    if start is not None:
        bands.append((start, float(f[-1])))
    step = float(f[1] - f[0]) if f.size > 1 else 0.0
    wide = [b for b in bands if (b[1] - b[0]) >= (_MIN_LOW_BAND_BINS - 1) * step * 0.999]
    return CoherenceCheck(
        ok=not wide,
        threshold=threshold,
        minimum=float(np.min(frf.coherence[mask])),
        low_bands_hz=tuple(bands),
    )


def _crossing_hz(f: FloatArray, ratio: FloatArray, start: int, either: bool = False) -> float | None:
    """First frequency at or after index `start` where `ratio` falls below 1/sqrt(2) (or, with
    `either`, leaves [1/sqrt(2), sqrt(2)]), interpolated in dB."""
    outside = ratio[start:] < _HALF_POWER
    if either:
        outside |= ratio[start:] > 1.0 / _HALF_POWER
    # The crossing must hold for _PERSIST_BINS bins: one bin pulled down by a nonlinearity or noise
    # (backlash, encoder steps) is not the bandwidth.
    persistent = outside.copy()
    for shift in range(1, _PERSIST_BINS):
        persistent[:-shift] &= outside[shift:]
        persistent[-shift:] &= outside[-1]
    hits = np.nonzero(persistent)[0]
    if hits.size == 0:
        return None
    i = start + int(hits[0])
    if i == 0:
        return float(f[0])
    db0 = 20.0 * math.log10(max(float(ratio[i - 1]), 1e-300))
    db1 = 20.0 * math.log10(max(float(ratio[i]), 1e-300))
    target = 20.0 * math.log10(_HALF_POWER) * (-1.0 if db1 > 0.0 and either else 1.0)
    if db0 == db1:
        return float(f[i])
    return float(f[i - 1] + (target - db0) * (f[i] - f[i - 1]) / (db1 - db0))


@dataclass(frozen=True, slots=True)
class BandwidthEstimate:
    """-3 dB bandwidth relative to the low-frequency gain, its uncertainty and a coherence verdict."""

    bandwidth_hz: float
    lower_hz: float  # coherence-based ~95 % bounds (Bendat & Piersol)
    upper_hz: float
    reference_gain: float  # mean |H| over the reference band
    estimator: FrfEstimator
    coherence_ok: bool
    low_coherence_bands_hz: tuple[tuple[float, float], ...]
    repetition_bandwidths_hz: tuple[float, ...] = ()
    warnings: tuple[str, ...] = ()

    @property
    def uncertainty_hz(self) -> float:
        """Half-width of the coherence-based bounds."""
        return (self.upper_hz - self.lower_hz) / 2.0

    @property
    def repetition_std_hz(self) -> float | None:
        """Sample standard deviation across repetitions (None with fewer than two)."""
        if len(self.repetition_bandwidths_hz) < 2:
            return None
        return float(np.std(self.repetition_bandwidths_hz, ddof=1))


def bandwidth_3db(
    frf: FrequencyResponse,
    *,
    estimator: FrfEstimator = FrfEstimator.H1,
    reference_band_hz: tuple[float, float] | None = None,
    max_hz: float | None = None,
    coherence_threshold: float = DEFAULT_COHERENCE_THRESHOLD,
    either_direction: bool = False,
    coherence_from_reference: bool = False,
) -> BandwidthEstimate:
    """First frequency where |H| falls 3 dB below its low-frequency gain.

    With `either_direction`, the first frequency where it leaves ± 3 dB of it: the rendered
    stiffness of CEP 2015 sec. 4.4.2 rises towards the spring's k_s when k_v < k_s.

    The reference gain is the mean |H| over `reference_band_hz` (default: the three lowest bins above
    DC); the crossing is searched above that band up to `max_hz` (default: the top of the estimate).
    Coherence is checked from the lowest bin (with `coherence_from_reference`, from the bottom of the
    reference band: the band the figure is read from) up to the crossing; a low value is reported,
    not hidden.
    """
    f = frf.frequency_hz
    gain = frf.gain(estimator)
    if reference_band_hz is None:
        ref = np.zeros(f.size, dtype=bool)
        ref[: min(3, f.size)] = True
    else:
        ref = (f >= reference_band_hz[0]) & (f <= reference_band_hz[1])
        if not np.any(ref):
            raise ConfigurationError(f"reference_band_hz={reference_band_hz}: contains no frequency bin")
    top = float(f[-1]) if max_hz is None else max_hz
    reference_gain = float(np.mean(gain[ref]))
    if not (math.isfinite(reference_gain) and reference_gain > 0.0):
        raise CalibrationError(
            f"reference gain {reference_gain}: the response is zero or not finite at low frequency"
        )
    start = int(np.nonzero(ref)[0][-1]) + 1
    within = f <= top
    ratio = gain / reference_gain
    eps = frf.gain_relative_error()
    bw = _crossing_hz(f[within], ratio[within], start, either_direction)
    if bw is None:
        raise CalibrationError(
            f"|H| stays within 3 dB of its low-frequency gain up to {top:.3g} Hz: excite a wider band"
        )
    # The bound curves that leave the ± 3 dB band first and last bracket the crossing.
    lo_curve = np.clip(ratio * (1.0 - 2.0 * eps), 0.0, None)[within]
    hi_curve = (ratio * (1.0 + 2.0 * eps))[within]
    crossings = [_crossing_hz(f[within], c, start, either_direction) for c in (lo_curve, hi_curve)]
    found = [c for c in crossings if c is not None]
    low_bound = min(found) if found else None
    high_bound = max(found) if len(found) == 2 else None
    lower = low_bound if low_bound is not None else float(f[start])
    upper = high_bound if high_bound is not None else top
    first = float(f[np.nonzero(ref)[0][0]]) if coherence_from_reference else float(f[0])
    check = check_coherence(frf, (first, max(bw, first)), coherence_threshold)
    warnings: tuple[str, ...] = () if not check.low_bands_hz else (check.describe(),)
    return BandwidthEstimate(
        bandwidth_hz=bw,
        lower_hz=min(lower, bw),
        upper_hz=max(upper, bw),
        reference_gain=reference_gain,
        estimator=estimator,
        coherence_ok=check.ok,
        low_coherence_bands_hz=check.low_bands_hz,
        warnings=warnings,
    )


def against_derivative(frf: FrequencyResponse) -> FrequencyResponse:
    """The response to the excitation's derivative, H(jw) / (jw): the coherence is unchanged.

    The rendered damping tau / dtheta is read this way from the angle record: the angle is what the
    encoder gives, its differentiated velocity carries a count's quantisation per tick.
    """
    jw = 2j * math.pi * frf.frequency_hz
    return FrequencyResponse(
        frequency_hz=frf.frequency_hz,
        h1=np.asarray(frf.h1 / jw, dtype=np.complex128),
        h2=np.asarray(frf.h2 / jw, dtype=np.complex128),
        coherence=frf.coherence,
        averages=frf.averages,
        sample_rate_hz=frf.sample_rate_hz,
    )


def measure_bandwidth(
    excitation: npt.ArrayLike,
    response: npt.ArrayLike,
    sample_rate_hz: float,
    *,
    repetitions: int = 1,
    segment_s: float | None = None,
    estimator: FrfEstimator = FrfEstimator.H1,
    reference_band_hz: tuple[float, float] | None = None,
    max_hz: float | None = None,
    coherence_threshold: float = DEFAULT_COHERENCE_THRESHOLD,
    either_direction: bool = False,
    coherence_from_reference: bool = False,
    of_derivative: bool = False,
) -> tuple[FrequencyResponse, BandwidthEstimate]:
    """FRF of the whole record and its bandwidth, plus the bandwidth of each repetition alone.

    `segment_s` defaults to half a repetition: a half sweep of an up-down chirp visits each
    frequency once (a whole sweep visits it twice, and the two visits interfere in alternate bins).
    Each repetition alone is one rectangular-window segment of one whole sweep: the repeated chirp is
    periodic in it, so its DFT has no leakage (with one average, H1 = Y / X bin by bin).
    With `of_derivative`, the response is to the excitation's derivative (`against_derivative`).
    """
    x = _as_signal("excitation", excitation)
    y = _as_signal("response", response)
    if repetitions < 1:
        raise ConfigurationError(f"repetitions={repetitions}: must be >= 1")
    if segment_s is None:
        segment_s = x.size / repetitions / sample_rate_hz / 2.0
    frf = estimate_frf(x, y, sample_rate_hz, segment_s=segment_s)
    if of_derivative:
        frf = against_derivative(frf)
    whole = bandwidth_3db(
        frf,
        estimator=estimator,
        reference_band_hz=reference_band_hz,
        max_hz=max_hz,
        coherence_threshold=coherence_threshold,
        either_direction=either_direction,
        coherence_from_reference=coherence_from_reference,
    )
    if repetitions == 1:
        return frf, whole
    chunk = x.size // repetitions
    per_rep: list[float] = []
    warnings = list(whole.warnings)
    for r in range(repetitions):
        part = slice(r * chunk, (r + 1) * chunk)
        try:
            rep_frf = estimate_frf(
                x[part],
                y[part],
                sample_rate_hz,
                segment_s=chunk / sample_rate_hz,
                overlap=0.0,
                window="boxcar",
            )
            if of_derivative:
                rep_frf = against_derivative(rep_frf)
            per_rep.append(
                bandwidth_3db(
                    rep_frf,
                    estimator=estimator,
                    reference_band_hz=reference_band_hz,
                    max_hz=max_hz,
                    either_direction=either_direction,
                ).bandwidth_hz
            )
        except CalibrationError as exc:
            warnings.append(f"repetition {r + 1}: {exc}")
    return frf, BandwidthEstimate(
        bandwidth_hz=whole.bandwidth_hz,
        lower_hz=whole.lower_hz,
        upper_hz=whole.upper_hz,
        reference_gain=whole.reference_gain,
        estimator=whole.estimator,
        coherence_ok=whole.coherence_ok,
        low_coherence_bands_hz=whole.low_coherence_bands_hz,
        repetition_bandwidths_hz=tuple(per_rep),
        warnings=tuple(warnings),
    )
