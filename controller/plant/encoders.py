"""Incremental encoders as the EPOS decodes them: integer counts after quadrature decoding.

Motor: 4096 counts/rev (magneto-resistive); output: 2000 counts/rev (HEDS 5540), CEP 2015 sec. 3.
The fault surface (freeze, jump) lets the simulated drive reproduce a stuck or slipping encoder.
"""

from __future__ import annotations

import math

from controller.errors import ConfigurationError

_TWO_PI = 2.0 * math.pi
_floor = math.floor  # read at every SYNC, for both encoders


class IncrementalEncoder:
    """Counts = floor(angle x counts_per_rev / 2 pi) + jump offset; frozen counts stay put."""

    __slots__ = ("_counts_per_rad", "_frozen_at", "_offset_counts", "counts_per_rev")

    def __init__(self, counts_per_rev: int) -> None:
        if counts_per_rev < 4:
            raise ConfigurationError(f"counts_per_rev={counts_per_rev}: must be >= 4")
        self.counts_per_rev = counts_per_rev
        self._counts_per_rad = counts_per_rev / _TWO_PI
        self._offset_counts = 0
        self._frozen_at: int | None = None

    def counts(self, angle_rad: float) -> int:
        """What the drive reads for the true angle."""
        if self._frozen_at is not None:
            return self._frozen_at
        return _floor(angle_rad * self._counts_per_rad) + self._offset_counts

    def angle_of_counts_rad(self, counts: int) -> float:
        """The angle a reader of `counts` infers (lower edge of the count)."""
        return counts / self._counts_per_rad

    @property
    def resolution_rad(self) -> float:
        return _TWO_PI / self.counts_per_rev

    def freeze(self, angle_rad: float) -> None:
        """Hold the current reading whatever the shaft does (broken cable, stuck disc)."""
        if self._frozen_at is None:
            self._frozen_at = self.counts(angle_rad)

    def jump(self, counts: int) -> None:
        """Add a step of `counts` to every later reading (missed or spurious pulses)."""
        self._offset_counts += counts
        if self._frozen_at is not None:
            self._frozen_at += counts

    @property
    def frozen(self) -> bool:
        return self._frozen_at is not None

    def clear(self) -> None:
        """Back to a healthy encoder, the jump forgotten."""
        self._frozen_at = None
        self._offset_counts = 0
