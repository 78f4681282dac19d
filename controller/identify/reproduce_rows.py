"""One row of `genu reproduce`'s table: an experiment, the paper's figure, Genu's, and whether the
sweep behind it passed its coherence check."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True, slots=True)
class Row:
    experiment: str
    paper: str  # the paper's figure and where it is printed
    paper_value: float | None
    genu_value: float
    unit: str
    note: str = ""
    # None: no sweep behind the figure; False: the sweep's coherence is too low to give it.
    coherence_ok: bool | None = None
    # A reading tested beside the parameter set (another controller, another design choice): shown,
    # but not counted among the figures the one parameter set meets.
    hypothesis: bool = False

    @property
    def ratio(self) -> float | None:
        if self.paper_value is None or self.paper_value == 0.0:
            return None
        return self.genu_value / self.paper_value

    @property
    def within_15_percent(self) -> bool | None:
        r = self.ratio
        return None if r is None else abs(r - 1.0) <= 0.15


@dataclass(frozen=True, slots=True)
class JobResult:
    rows: tuple[Row, ...]
    plots: dict[str, Any] = field(default_factory=dict)
