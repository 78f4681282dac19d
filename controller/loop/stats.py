"""Bounded-memory timing statistics of the loop: a fixed-bin histogram per quantity.

A 60 s session at 1 kHz is 60 000 ticks; keeping every one would grow without bound over a day of
therapy, so each quantity goes into 1 us bins (exact max kept aside) and percentiles are read from
the cumulative counts. Cost per sample: one index computation and one list increment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


class RunningHistogram:
    """Histogram of non-negative durations in `bin_s` bins up to `range_s`, with an overflow bin."""

    def __init__(self, bin_s: float = 1e-6, range_s: float = 0.02) -> None:
        if not (bin_s > 0.0 and range_s > bin_s):
            raise ValueError(f"bin_s={bin_s} and range_s={range_s} must satisfy 0 < bin_s < range_s")
        self.bin_s = bin_s
        self._n_bins = math.ceil(range_s / bin_s)
        self._counts = [0] * (self._n_bins + 1)  # last bin: overflow
        self.count = 0
        self.max_s = 0.0
        self.total_s = 0.0

    def add(self, value_s: float) -> None:
        if value_s < 0.0:
            value_s = 0.0
        index = int(value_s / self.bin_s)
        self._counts[index if index < self._n_bins else self._n_bins] += 1
        self.count += 1
        self.total_s += value_s
        if value_s > self.max_s:
            self.max_s = value_s

    def quantile(self, q: float) -> float:
        """Upper edge of the bin holding the q-quantile (so it never under-reports); 0 when empty."""
        return self.quantiles((q,))[0]

    def quantiles(self, qs: tuple[float, ...]) -> tuple[float, ...]:
        """Several quantiles in one pass over the bins (a few ms: not for inside a tick)."""
        for q in qs:
            if not 0.0 <= q <= 1.0:
                raise ValueError(f"q={q} must lie in [0, 1]")
        if self.count == 0:
            return tuple(0.0 for _ in qs)
        ranks = [max(1, math.ceil(q * self.count)) for q in qs]
        found: dict[int, float] = {}
        seen = 0
        for index, n in enumerate(self._counts):
            if n == 0:
                continue
            seen += n
            for rank in ranks:
                if rank not in found and seen >= rank:
                    edge = self.max_s if index >= self._n_bins else (index + 1) * self.bin_s
                    found[rank] = min(edge, self.max_s)
            if len(found) == len(set(ranks)):
                break
        return tuple(found.get(rank, self.max_s) for rank in ranks)

    def mean(self) -> float:
        return self.total_s / self.count if self.count else 0.0

    def summary(self) -> DurationSummary:
        p50, p99 = self.quantiles((0.5, 0.99))
        return DurationSummary(p50_s=p50, p99_s=p99, max_s=self.max_s, mean_s=self.mean())


@dataclass(frozen=True, slots=True)
class DurationSummary:
    p50_s: float
    p99_s: float
    max_s: float
    mean_s: float


@dataclass(frozen=True, slots=True)
class LoopStats:
    """What the loop did so far. Period error = |measured period − nominal period|."""

    ticks: int
    overruns: int
    skipped_ticks: int
    max_consecutive_overruns: int
    lateness: DurationSummary  # actual start − scheduled deadline
    period_error: DurationSummary
    compute: DurationSummary
    gc_collections: int
