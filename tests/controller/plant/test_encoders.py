import math

import pytest

from controller.errors import ConfigurationError
from controller.plant.encoders import IncrementalEncoder


def test_quantisation_to_whole_counts() -> None:
    e = IncrementalEncoder(2000)
    step = 2 * math.pi / 2000
    assert e.counts(0.0) == 0
    assert e.counts(0.999 * step) == 0
    assert e.counts(1.001 * step) == 1
    assert e.counts(-0.001 * step) == -1
    assert e.counts(2 * math.pi) == 2000
    assert e.resolution_rad == pytest.approx(step)


def test_reading_error_bounded_by_one_count() -> None:
    e = IncrementalEncoder(4096)
    for k in range(1000):
        angle = -3.0 + k * 0.00731
        err = angle - e.angle_of_counts_rad(e.counts(angle))
        assert 0.0 <= err < e.resolution_rad


def test_freeze_and_jump() -> None:
    e = IncrementalEncoder(2000)
    e.freeze(0.5)
    frozen = e.counts(0.5)
    assert e.counts(1.5) == frozen
    e.jump(7)
    assert e.counts(2.0) == frozen + 7
    e.clear()
    assert not e.frozen
    assert e.counts(1.0) == math.floor(1.0 * 2000 / (2 * math.pi))
    e.jump(-3)
    assert e.counts(1.0) == math.floor(1.0 * 2000 / (2 * math.pi)) - 3


def test_too_coarse_refused() -> None:
    with pytest.raises(ConfigurationError, match="counts_per_rev"):
        IncrementalEncoder(2)
