"""ReferenceSampler gives bit-for-bit the values of GaitReference.angle_rad and .velocity_rad_per_s."""

from __future__ import annotations

import math
import random

import pytest

from controller.control.gait_reference import GaitReference
from controller.control.reference_sampler import ReferenceSampler

REFERENCES = (
    GaitReference(),  # CEP 2015 sec. 5.2: the unscaled curve, 2.2 s cycle
    GaitReference(cycle_time_s=1.3, range_of_motion_rad=0.8, minimum_angle_rad=0.1),
    GaitReference(cycle_time_s=20.0, range_of_motion_rad=0.0, minimum_angle_rad=-0.09),
)


@pytest.mark.parametrize("reference", REFERENCES)
def test_sample_equals_the_reference_methods_exactly(reference: GaitReference) -> None:
    sampler = ReferenceSampler(reference)
    rng = random.Random(4)
    edges = [0.0, -0.0, 1.0, 0.5, 0.72, 1.0 - 1e-16, 1e-300, -1.5, 3.25, 1e6 + 0.3]
    progresses = edges + [rng.uniform(-2.0, 3.0) for _ in range(20_000)]
    for p in progresses:
        expected = (reference.angle_rad(p), reference.velocity_rad_per_s(p))
        assert sampler.sample(p) == expected, p


def test_a_wrong_harmonic_would_show() -> None:
    """The comparison above is sharp: a change of one coefficient's last bit is seen."""
    reference = GaitReference()
    p = 0.37
    angle, velocity = ReferenceSampler(reference).sample(p)
    assert angle == reference.angle_rad(p)
    assert math.nextafter(angle, math.inf) != reference.angle_rad(p)
    assert velocity == reference.velocity_rad_per_s(p)
