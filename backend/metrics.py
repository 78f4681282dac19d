"""Summary metrics of a recorded session, computed from its stored samples."""

from __future__ import annotations

import math
import sqlite3
from typing import Any

import numpy as np
from pydantic import BaseModel
from scipy.signal import find_peaks

from backend.sample_store import iter_batches
from controller.contract.messages import channels


class SessionMetrics(BaseModel):
    """GET /api/sessions/{id}/metrics: what `compute_metrics` returns (None: no samples to say it)."""

    sample_count: int
    duration_s: float
    gait_cycles: int
    cadence_steps_per_min: float
    knee_min_deg: float | None
    knee_max_deg: float | None
    knee_rom_deg: float
    rms_torque_error_nm: float | None
    assistance_work_positive_j: float
    assistance_work_net_j: float
    mean_stiffness_nm_per_rad: float | None
    loop_period_mean_us: float | None
    loop_jitter_us: float | None
    loop_period_max_us: float | None
    overruns: int


_COLUMNS = channels(
    "t_s",
    "knee_angle_rad",
    "knee_velocity_rad_per_s",
    "stiffness_nm_per_rad",
    "damping_nm_s_per_rad",
    "desired_torque_nm",
    "measured_torque_nm",
    "period_us",
    "overrun",
)
#: A gait cycle is one swing of the measured knee: a flexion peak standing out this far (normal
#: walking flexes about 60° in swing against 5-20° in stance; a hemiparetic swing often 30°) ...
SWING_PROMINENCE_DEG = 15.0
#: ... at most one per this (a stride of 0.7 s is a run, not a walk).
MIN_STRIDE_S = 0.7


def count_gait_cycles(t_s: np.ndarray, knee_deg: np.ndarray) -> int:
    """Gait cycles from the knee's measured motion, not the reference's clock: a knee that does not
    move has walked no cycle, whatever the gait phase estimate said (scipy.signal.find_peaks)."""
    if len(t_s) < 3:
        return 0
    rate_hz = (len(t_s) - 1) / max(float(t_s[-1] - t_s[0]), 1e-9)
    peaks, _ = find_peaks(
        knee_deg, prominence=SWING_PROMINENCE_DEG, distance=max(1, int(MIN_STRIDE_S * rate_hz))
    )
    return len(peaks)


def compute_metrics(conn: sqlite3.Connection, session_id: int) -> dict[str, Any]:
    parts: dict[str, list[np.ndarray]] = {name: [] for name in _COLUMNS}
    for batch in iter_batches(conn, session_id):  # only the columns needed stay in memory
        for name in _COLUMNS:
            parts[name].append(batch.column(name).to_numpy(zero_copy_only=False).astype(np.float64))
    n = sum(len(p) for p in parts["t_s"])
    if n == 0:
        return {
            "sample_count": 0,
            "duration_s": 0.0,
            "gait_cycles": 0,
            "cadence_steps_per_min": 0.0,
            "knee_min_deg": None,
            "knee_max_deg": None,
            "knee_rom_deg": 0.0,
            "rms_torque_error_nm": None,
            "assistance_work_positive_j": 0.0,
            "assistance_work_net_j": 0.0,
            "mean_stiffness_nm_per_rad": None,
            "loop_period_mean_us": None,
            "loop_jitter_us": None,
            "loop_period_max_us": None,
            "overruns": 0,
        }
    col = {name: np.concatenate(parts[name]) for name in _COLUMNS}
    t = col["t_s"]
    duration_s = float(t[-1] - t[0]) if n > 1 else 0.0
    knee_deg = np.degrees(col["knee_angle_rad"])
    wraps = count_gait_cycles(t, knee_deg)
    error = col["desired_torque_nm"] - col["measured_torque_nm"]
    # Work done by the orthosis on the knee: integral of torque times knee velocity.
    power_w = col["measured_torque_nm"] * col["knee_velocity_rad_per_s"]
    dt = np.diff(t, prepend=t[0])
    period = col["period_us"]
    minutes = duration_s / 60.0
    return {
        "sample_count": n,
        "duration_s": duration_s,
        "gait_cycles": wraps,
        # Two steps per gait cycle (stride).
        "cadence_steps_per_min": (2.0 * wraps / minutes) if minutes > 0 else 0.0,
        "knee_min_deg": float(knee_deg.min()),
        "knee_max_deg": float(knee_deg.max()),
        "knee_rom_deg": float(knee_deg.max() - knee_deg.min()),
        "rms_torque_error_nm": float(math.sqrt(float(np.mean(error**2)))),
        "assistance_work_positive_j": float(np.sum(np.clip(power_w, 0.0, None) * dt)),
        "assistance_work_net_j": float(np.sum(power_w * dt)),
        "mean_stiffness_nm_per_rad": float(np.mean(col["stiffness_nm_per_rad"])),
        "loop_period_mean_us": float(np.mean(period)),
        "loop_jitter_us": float(np.std(period)),
        "loop_period_max_us": float(np.max(period)),
        "overruns": int(np.count_nonzero(col["overrun"])),
    }
