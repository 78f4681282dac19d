"""The orthosis description: one home for encoders and gear, validated."""

from __future__ import annotations

import math

import pytest

from controller.contract.orthosis import ORTHOSIS, OrthosisDescription
from controller.control import published
from controller.device import epos_objects
from controller.errors import ConfigurationError
from controller.safety import limits


def test_the_layers_take_their_facts_from_the_description() -> None:
    assert (ORTHOSIS.motor_counts_per_rev, ORTHOSIS.knee_counts_per_rev, ORTHOSIS.gear_ratio) == (
        4096,
        2000,
        150.0,
    )
    assert (
        published.MOTOR_ENCODER_COUNTS_PER_REV
        == limits.MOTOR_COUNTS_PER_REV
        == epos_objects.MOTOR_COUNTS_PER_REV
    )
    assert (
        published.OUTPUT_ENCODER_COUNTS_PER_REV
        == limits.OUTPUT_COUNTS_PER_REV
        == ORTHOSIS.knee_counts_per_rev
    )
    assert published.GEAR_RATIO == limits.GEAR_RATIO == epos_objects.GEAR_RATIO == ORTHOSIS.gear_ratio
    assert ORTHOSIS.knee_rad_per_count == pytest.approx(2 * math.pi / 2000)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("motor_counts_per_rev", 4095),
        ("knee_counts_per_rev", 0),
        ("knee_counts_per_rev", True),
        ("gear_ratio", math.nan),
    ],
)
def test_impossible_values_are_refused_with_the_field(field: str, value: object) -> None:
    with pytest.raises(ConfigurationError, match=f"OrthosisDescription.{field}="):
        OrthosisDescription(**{field: value})  # type: ignore[arg-type]
