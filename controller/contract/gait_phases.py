"""Which schedule phase a gait progress falls in: the controller's rule, shared with the backend
that reads a recording's phases (backend/end_support.py)."""

from __future__ import annotations

from collections.abc import Sequence

#: A phase's transition time when a schedule names none, s.
DEFAULT_TRANSITION_S = 0.1


def phase_index(end_percents: Sequence[float], progress: float) -> int:
    """The phase of `progress` (gait cycles; only the fraction counts) among phases that end at
    `end_percents` (percent of the cycle, ascending): the first that ends after it, else the last."""
    percent = (progress % 1.0) * 100.0
    for i, end in enumerate(end_percents):
        if percent < end:
            return i
    return len(end_percents) - 1
