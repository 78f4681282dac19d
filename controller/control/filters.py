"""Cheap per-sample filters for the measurement path, designed once with scipy.signal."""

from __future__ import annotations

import math

from scipy import signal

from controller.errors import ConfigurationError


class Biquad:
    """Second-order IIR section in transposed direct form II, on plain floats.

    Designed once (scipy.signal.butter); `step()` costs a handful of multiplications.
    """

    __slots__ = ("_a1", "_a2", "_b0", "_b1", "_b2", "_z1", "_z2")

    def __init__(self, b: tuple[float, float, float], a: tuple[float, float, float]) -> None:
        if a[0] == 0.0 or not all(math.isfinite(v) for v in (*b, *a)):
            raise ConfigurationError(f"biquad coefficients invalid: b={b}, a={a}")
        self._b0, self._b1, self._b2 = (v / a[0] for v in b)
        self._a1, self._a2 = a[1] / a[0], a[2] / a[0]
        self._z1 = 0.0
        self._z2 = 0.0

    @classmethod
    def butterworth_lowpass(cls, cutoff_hz: float, sample_rate_hz: float) -> Biquad:
        """2nd-order Butterworth low-pass (CEP 2015 sec. 4.1 uses 50 Hz on the torque estimate)."""
        if not (math.isfinite(sample_rate_hz) and sample_rate_hz > 0.0):
            raise ConfigurationError(f"sample_rate_hz={sample_rate_hz}: must be finite and > 0")
        nyquist = sample_rate_hz / 2.0
        if not (math.isfinite(cutoff_hz) and 0.0 < cutoff_hz < nyquist):
            raise ConfigurationError(
                f"cutoff_hz={cutoff_hz}: must lie in (0, {nyquist}) Hz at {sample_rate_hz} Hz sampling"
            )
        b, a = signal.butter(2, cutoff_hz, btype="low", fs=sample_rate_hz)
        return cls((float(b[0]), float(b[1]), float(b[2])), (float(a[0]), float(a[1]), float(a[2])))

    @property
    def coefficients(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        return (self._b0, self._b1, self._b2), (1.0, self._a1, self._a2)

    def step(self, x: float) -> float:
        y = self._b0 * x + self._z1
        self._z1 = self._b1 * x - self._a1 * y + self._z2
        self._z2 = self._b2 * x - self._a2 * y
        return y

    def reset(self, value: float = 0.0) -> None:
        """Set the state as if `value` had been the input for ever (no start-up transient)."""
        dc = (self._b0 + self._b1 + self._b2) / (1.0 + self._a1 + self._a2)
        y = value * dc
        self._z2 = self._b2 * value - self._a2 * y
        self._z1 = self._b1 * value - self._a1 * y + self._z2
