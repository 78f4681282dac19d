import itertools
import math

import numpy as np
import pytest

from controller.control.gait_reference import (
    NORMAL_GAIT_KEY_POINTS_DEG,
    PERRY_PHASES,
    GaitReference,
    is_stance,
    normal_knee_angle_rad,
    phase_at,
    phase_bounds_percent,
)
from controller.errors import ConfigurationError
from controller.modes import GaitPhase


def test_fit_passes_near_the_key_points() -> None:
    for percent, deg in NORMAL_GAIT_KEY_POINTS_DEG:
        assert math.degrees(normal_knee_angle_rad(percent / 100)) == pytest.approx(deg, abs=1.0)


def test_shape_features() -> None:
    p = np.linspace(0, 1, 1001)
    deg = np.degrees([normal_knee_angle_rad(float(x)) for x in p])
    assert 2.0 <= deg[0] <= 7.0
    lr = slice(100, 201)  # 10-20 %
    assert 15.0 <= deg[lr].max() <= 20.0
    assert 0.12 <= p[lr][np.argmax(deg[lr])] <= 0.18
    swing = slice(600, 901)
    assert 58.0 <= deg[swing].max() <= 66.0
    assert 0.69 <= p[swing][np.argmax(deg[swing])] <= 0.75
    assert 3.0 <= deg[350:451].min() <= 7.0
    assert deg[-1] == pytest.approx(deg[0], abs=1e-9)  # periodic


def test_scaling_and_derivative() -> None:
    ref = GaitReference(cycle_time_s=3.0, range_of_motion_rad=0.5, minimum_angle_rad=0.1)
    p = np.linspace(0, 1, 3001)
    a = np.array([ref.angle_rad(float(x)) for x in p])
    assert a.min() == pytest.approx(0.1, abs=1e-4)
    assert a.max() == pytest.approx(0.6, abs=1e-4)
    v = np.array([ref.velocity_rad_per_s(float(x)) for x in p])
    numeric = np.gradient(a, p * 3.0)
    assert np.abs(v - numeric)[5:-5].max() < 1e-3
    prog, ang, _vel = ref.at_time(4.5)
    assert prog == pytest.approx(0.5)
    assert ang == pytest.approx(ref.angle_rad(0.5))


def test_perry_phases() -> None:
    assert phase_at(0.0) is GaitPhase.LOADING_RESPONSE
    assert phase_at(0.20) is GaitPhase.MID_STANCE
    assert phase_at(0.40) is GaitPhase.TERMINAL_STANCE
    assert phase_at(0.55) is GaitPhase.PRE_SWING
    assert phase_at(0.70) is GaitPhase.INITIAL_SWING
    assert phase_at(0.80) is GaitPhase.MID_SWING
    assert phase_at(0.95) is GaitPhase.TERMINAL_SWING
    assert phase_at(1.0) is GaitPhase.LOADING_RESPONSE
    ends = [phase_bounds_percent(ph) for ph in GaitPhase]
    assert ends[0][0] == 0.0 and ends[-1][1] == 100.0
    assert all(a[1] == b[0] for a, b in itertools.pairwise(ends))
    assert is_stance(GaitPhase.PRE_SWING) and not is_stance(GaitPhase.INITIAL_SWING)


def test_phase_at_follows_the_perry_table_at_every_boundary() -> None:
    """The bisection names the first phase whose end exceeds the progress, as the table reads."""
    ends = [end for _phase, _start, end in PERRY_PHASES]
    assert ends == sorted(set(ends))  # the bisection needs increasing ends

    def by_table(progress: float) -> GaitPhase:
        percent = (progress % 1.0) * 100.0
        return next((ph for ph, _start, end in PERRY_PHASES if percent < end), GaitPhase.TERMINAL_SWING)

    rng = np.random.default_rng(7)
    edges = [0.0, -0.0, 1.0, math.nan, -0.01, 2.999]
    edges += [e / 100.0 + d for e in ends for d in (-1e-12, 0.0, 1e-12)]
    for progress in [*edges, *rng.uniform(-3.0, 3.0, 5000)]:
        assert phase_at(float(progress)) is by_table(float(progress)), progress


def test_bad_reference_refused() -> None:
    with pytest.raises(ConfigurationError, match="cycle_time_s"):
        GaitReference(cycle_time_s=0.0)
    with pytest.raises(ConfigurationError, match="range_of_motion_rad"):
        GaitReference(range_of_motion_rad=math.inf)
