"""Excitation signals of the characterization procedures."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import signal

from controller.errors import ConfigurationError

FloatArray = npt.NDArray[np.float64]


def _finite_positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0.0):
        raise ConfigurationError(f"{name}={value}: must be finite and > 0")


@dataclass(frozen=True, slots=True)
class ChirpSpec:
    """Up-down linear chirp, repeated (CEP 2015 sec. 4.3.1: 5 N m, 0 -> 20 -> 0 Hz in 20 s, four times)."""

    amplitude: float = 5.0
    start_hz: float = 0.0
    stop_hz: float = 20.0
    sweep_s: float = 20.0  # one up-and-down sweep
    repetitions: int = 4
    offset: float = 0.0

    def __post_init__(self) -> None:
        _finite_positive("amplitude", self.amplitude)
        _finite_positive("sweep_s", self.sweep_s)
        _finite_positive("stop_hz", self.stop_hz)
        if not (math.isfinite(self.start_hz) and 0.0 <= self.start_hz < self.stop_hz):
            raise ConfigurationError(f"start_hz={self.start_hz}: must be finite, >= 0 and below stop_hz")
        if not (1 <= self.repetitions <= 100):
            raise ConfigurationError(f"repetitions={self.repetitions}: must lie in [1, 100]")
        if not math.isfinite(self.offset):
            raise ConfigurationError(f"offset={self.offset}: must be finite")

    @property
    def duration_s(self) -> float:
        return self.sweep_s * self.repetitions

    def check_sampling(self, sample_rate_hz: float) -> None:
        """Refuse a sweep whose top frequency the loop cannot represent (want 5 samples per period)."""
        _finite_positive("sample_rate_hz", sample_rate_hz)
        if self.stop_hz > sample_rate_hz / 5.0:
            raise ConfigurationError(
                f"stop_hz={self.stop_hz}: must be at most sample_rate_hz/5 = {sample_rate_hz / 5.0} Hz"
            )

    def samples(self, sample_rate_hz: float) -> FloatArray:
        """The whole excitation sampled at `sample_rate_hz`, starting at `offset` with zero slope."""
        self.check_sampling(sample_rate_hz)
        n_half = round(self.sweep_s / 2.0 * sample_rate_hz)
        t = np.arange(n_half) / sample_rate_hz
        half = self.sweep_s / 2.0
        # phi=-90 turns scipy's cosine into a sine, so the torque starts at the offset.
        up = signal.chirp(t, f0=self.start_hz, t1=half, f1=self.stop_hz, method="linear", phi=-90.0)
        # The down sweep continues the phase of the up sweep, so the signal and its slope are continuous.
        end_phase_rad = 2.0 * math.pi * (self.start_hz * half + (self.stop_hz - self.start_hz) * half / 2.0)
        down = signal.chirp(
            t,
            f0=self.stop_hz,
            t1=half,
            f1=self.start_hz,
            method="linear",
            phi=math.degrees(end_phase_rad) - 90.0,
        )
        one = np.concatenate([up, down])
        return np.asarray(self.offset + self.amplitude * np.tile(one, self.repetitions), dtype=np.float64)
