"""The orthosis description: one home for encoders, gear, motor speed and springs, validated."""

from __future__ import annotations

import math

import pytest

from controller.contract.orthosis import ORTHOSIS, OrthosisDescription
from controller.control import published, torque
from controller.device import drive_configuration, epos_objects
from controller.errors import ConfigurationError
from controller.plant import parameters
from controller.safety import limits
from controller.settings import DEVICE_KNEE_MAX_RAD, DEVICE_KNEE_MIN_RAD, DEVICE_TORQUE_LIMIT_NM
from controller.sim import lockstep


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


def test_motor_speed_springs_and_range_have_one_home() -> None:
    rpm = ORTHOSIS.motor_max_speed_rpm
    assert rpm == 8200.0
    assert rpm == limits.MOTOR_MAX_SPEED_RPM
    assert (
        torque.MOTOR_MAX_SPEED_RAD_PER_S
        == limits.MOTOR_MAX_SPEED_RAD_PER_S
        == pytest.approx(rpm * math.pi / 30)
    )
    assert drive_configuration.MOTOR_MAX_SPEED_RPM == lockstep.MAX_TARGET_RPM == round(rpm)
    plant = parameters.default_parameters()
    assert plant.drive.max_motor_speed_rpm == rpm and plant.drive.gear_ratio == ORTHOSIS.gear_ratio
    for spring in ORTHOSIS.springs:
        pair = (spring.stiffness_extension_nm_per_rad, spring.stiffness_compression_nm_per_rad)
        assert limits.SPRING_STIFFNESS_NM_PER_RAD[spring.number] == pair
        assert published.SPRINGS[spring.number] is spring
        sim = parameters.SPRINGS[spring.number]
        assert (sim.stiffness_extension_nm_per_rad, sim.stiffness_compression_nm_per_rad) == pair
    assert (
        ORTHOSIS.design_torque_nm,
        ORTHOSIS.knee_min_rad,
        ORTHOSIS.knee_max_rad,
    ) == (DEVICE_TORQUE_LIMIT_NM, DEVICE_KNEE_MIN_RAD, DEVICE_KNEE_MAX_RAD)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("motor_counts_per_rev", 4095),
        ("knee_counts_per_rev", 0),
        ("knee_counts_per_rev", True),
        ("gear_ratio", math.nan),
        ("motor_max_speed_rpm", -1.0),
        ("design_torque_nm", math.inf),
        ("knee_min_rad", 3.0),
        ("knee_speed_limit_rad_per_s", 6.0),
        ("springs", ()),
    ],
)
def test_impossible_values_are_refused_with_the_field(field: str, value: object) -> None:
    with pytest.raises(ConfigurationError, match=f"OrthosisDescription.{field}"):
        OrthosisDescription(**{field: value})  # type: ignore[arg-type]
