"""A limit refuses, never clamps, and names the field; the limits follow the orthosis description."""

from __future__ import annotations

import dataclasses
import math

import pytest

from controller.contract.errors import CommandRejected, ConfigurationError
from controller.contract.limits import LIMITS, Limit, setting_limits
from controller.contract.orthosis import ORTHOSIS


@pytest.mark.parametrize("value", [-0.1, 150.01, math.nan, math.inf])
def test_a_value_outside_is_refused_with_its_field(value: float) -> None:
    with pytest.raises(CommandRejected, match=r"stiffness_nm_per_rad=.*\[0, 150\] N m/rad") as e:
        LIMITS.stiffness_nm_per_rad.check("stiffness_nm_per_rad", value)
    assert e.value.field == "stiffness_nm_per_rad"


def test_an_exclusive_floor_refuses_the_floor_itself() -> None:
    assert LIMITS.torque_limit_nm.check("torque_limit_nm", 15.0) == 15.0
    with pytest.raises(CommandRejected, match=r"\(0, 15\]"):
        LIMITS.torque_limit_nm.check("torque_limit_nm", 0.0)


def test_limits_follow_the_description() -> None:
    smaller = dataclasses.replace(ORTHOSIS, design_torque_nm=8.0, knee_max_rad=1.5)
    limits = setting_limits(smaller)
    assert limits.torque_limit_nm.high == limits.torque_amplitude_nm.high == 8.0
    assert limits.knee_angle_rad.high == 1.5


def test_an_empty_limit_is_refused() -> None:
    with pytest.raises(ConfigurationError):
        Limit(1.0, 1.0, "s")
