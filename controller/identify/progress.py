"""Progress reporting shared by every characterization procedure."""

from __future__ import annotations

from collections.abc import Callable

#: fraction done in [0, 1] and a message a rehabilitation engineer can read.
ProgressCallback = Callable[[float, str], None]


def no_progress(fraction: float, message: str) -> None:
    """Default callback: say nothing."""


def scaled(progress: ProgressCallback, start: float, stop: float) -> ProgressCallback:
    """A callback that maps its own 0..1 onto [start, stop] of `progress` (for a step of a longer run)."""

    def report(fraction: float, message: str) -> None:
        f = min(1.0, max(0.0, fraction))
        progress(start + (stop - start) * f, message)

    return report
