import dataclasses
import pickle

import pytest

from controller.control.sensing import SpringCalibration
from controller.device.drive_io import DriveFeedback
from controller.records import builder


def test_built_record_is_the_frozen_dataclass_itself() -> None:
    build = builder(DriveFeedback)
    fast = build(0x37, 120, -5, 40, 310, 1.25, True)
    slow = DriveFeedback(0x37, 120, -5, 40, 310, 1.25, True)
    assert type(fast) is DriveFeedback
    assert fast == slow and hash(fast) == hash(slow)
    assert (
        build(
            statusword=0x37,
            motor_position_counts=120,
            motor_velocity_rpm=-5,
            output_position_counts=40,
            current_ma=310,
            timestamp_s=1.25,
            fresh=True,
        )
        == slow
    )
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.current_ma = 0  # type: ignore[misc]
    assert dataclasses.replace(fast, fresh=False) == DriveFeedback(0x37, 120, -5, 40, 310, 1.25, False)
    assert pickle.loads(pickle.dumps(fast)) == slow


def test_every_field_is_required() -> None:
    with pytest.raises(TypeError):
        builder(DriveFeedback)(0x37, 120, -5, 40, 310, 1.25)  # `fresh` has a default in the class


def test_refuses_records_it_would_not_validate_or_cannot_build() -> None:
    with pytest.raises(TypeError, match="__post_init__"):
        builder(SpringCalibration)

    @dataclasses.dataclass(slots=True)
    class Mutable:
        x: float

    @dataclasses.dataclass(frozen=True)
    class NoSlots:
        x: float

    with pytest.raises(TypeError, match="frozen"):
        builder(Mutable)
    with pytest.raises(TypeError, match="slots"):
        builder(NoSlots)
