"""The stiffness each schedule phase gave at the end of a recorded session, read from its samples.

Assist-as-needed changes a phase's stiffness once per gait cycle and the schedule follower ramps to
the new value over the phase's transition time from the phase's start (controller/assist/,
controller/control/schedule.py; the phase rule is controller/contract/gait_phases.py), so the value
a phase settled on in its last complete pass is the stiffness at the pass's last sample (a pass the
session ended in counts once it has lasted the phase's transition time; before that the pass before
it does). Only the session's tail is decoded:
a window of samples back from the last, doubled until every phase has settled once or the whole
session is read.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from backend.sample_store import iter_batches
from controller.contract.enums import ControlMode
from controller.contract.gait_phases import DEFAULT_TRANSITION_S, phase_index

#: The first window: 8 s at 1 kHz, three gait cycles of the 2.2 s reference (CEP 2015 sec. 5.2).
FIRST_WINDOW_SAMPLES = 8192


def _tail(conn: sqlite3.Connection, session_id: int, lo: int, hi: int) -> tuple[np.ndarray, ...]:
    """Time, gait progress, stiffness and whether the sample follows the schedule, lo..hi."""
    parts: dict[str, list[np.ndarray]] = {"t_s": [], "gait_progress": [], "stiffness_nm_per_rad": []}
    scheduled: list[np.ndarray] = []
    for batch in iter_batches(conn, session_id, lo, hi):
        for name, part in parts.items():
            part.append(batch.column(name).to_numpy(zero_copy_only=False).astype(np.float64))
        modes = batch.column("mode").to_pylist()
        scheduled.append(np.array([m == ControlMode.VARIABLE_IMPEDANCE.value for m in modes], dtype=bool))
    if not scheduled:
        return np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0, dtype=bool)
    t, progress, stiffness = (np.concatenate(p) for p in parts.values())
    return t, progress, stiffness, np.concatenate(scheduled)


def _settled(
    phases: Sequence[Mapping[str, Any]],
    t: np.ndarray,
    progress: np.ndarray,
    stiffness: np.ndarray,
    scheduled: np.ndarray,
) -> list[float | None]:
    """Per phase, the stiffness at the end of its last pass that settled: one the knee went on from
    into the next phase, or one that lasted the phase's transition time (the session may end in a
    phase); None when no pass in the window settled."""
    # The phase of each sample by the controller's own rule; -1 outside the schedule's mode.
    ends = [float(p["end_percent"]) for p in phases]
    index = np.array(
        [phase_index(ends, float(p)) if s else -1 for p, s in zip(progress, scheduled, strict=True)],
        dtype=np.int64,
    )
    values: list[float | None] = []
    for i, phase in enumerate(phases):
        inside = np.flatnonzero(index == i)
        passes = np.split(inside, np.flatnonzero(np.diff(inside) > 1) + 1) if len(inside) else []
        value = None
        for run in reversed(passes):
            last = int(run[-1])
            went_on = last + 1 < len(index) and index[last + 1] >= 0
            if went_on or t[last] - t[run[0]] >= float(phase.get("transition_s", DEFAULT_TRANSITION_S)):
                value = float(stiffness[last])
                break
        values.append(value)
    return values


def end_stiffness(
    conn: sqlite3.Connection,
    session_id: int,
    first_seq: int | None,
    last_seq: int | None,
    phases: Sequence[Mapping[str, Any]],
) -> list[float | None]:
    """Per schedule phase, the stiffness (N m/rad) it settled on at the end of the session's
    recording; None for a phase the recording never reached."""
    # Only where each phase lies matters here: the boundaries, and the controller's phase rule.
    if first_seq is None or last_seq is None:
        return [None] * len(phases)
    window = FIRST_WINDOW_SAMPLES
    while True:
        lo = max(first_seq, last_seq - window + 1)
        values = _settled(phases, *_tail(conn, session_id, lo, last_seq))
        if all(v is not None for v in values) or lo == first_seq:
            return values
        window *= 2
