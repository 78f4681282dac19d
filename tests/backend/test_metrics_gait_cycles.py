"""Gait cycles are counted from the knee's measured motion, not the reference's clock: a knee that
does not move walked no cycle (backend/metrics.py count_gait_cycles)."""

from __future__ import annotations

import numpy as np

from backend.metrics import count_gait_cycles
from controller.control.gait_reference import GaitReference

RATE_HZ = 200.0


def _normal_gait(cycles: int, cycle_s: float) -> tuple[np.ndarray, np.ndarray]:
    ref = GaitReference(cycle_time_s=cycle_s)
    t = np.arange(0.0, cycles * cycle_s, 1.0 / RATE_HZ)
    knee = np.degrees([ref.angle_rad((x / cycle_s) % 1.0) for x in t])
    return t, knee


def test_one_cycle_per_swing_of_a_normal_gait_with_its_stance_flexion() -> None:
    t, knee = _normal_gait(10, 3.0)
    rng = np.random.default_rng(1)
    assert count_gait_cycles(t, knee + rng.normal(0.0, 0.3, len(knee))) == 10


def test_a_still_knee_walked_no_cycle_whatever_its_noise() -> None:
    t = np.arange(0.0, 60.0, 1.0 / RATE_HZ)
    rng = np.random.default_rng(2)
    assert count_gait_cycles(t, rng.normal(0.0, 0.5, len(t))) == 0
    assert count_gait_cycles(t, np.zeros_like(t)) == 0
    assert count_gait_cycles(t[:2], np.zeros(2)) == 0
