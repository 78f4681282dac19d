"""`safety_inputs` builds the supervisor's inputs positionally: each keyword lands in its own field."""

from __future__ import annotations

from typing import Any, get_origin, get_type_hints

import pytest

from controller.modes import ControlMode
from controller.safety.tick_io import SafetyInputs, safety_inputs

#: One value for every field of a type, and a second one that only the field under test gets.
_BASE: dict[Any, tuple[Any, Any]] = {
    float: (0.25, 7.5),
    int: (3, 11),
    bool: (False, True),
    ControlMode: (ControlMode.TRANSPARENT, ControlMode.POSITION_HOLD),
    tuple: ((), (0x8130,)),  # tuple[int, ...]
}


@pytest.mark.parametrize("name", SafetyInputs._fields)
def test_each_keyword_lands_in_its_own_field(name: str) -> None:
    # The generic's origin: compiled, the class's annotations keep only `tuple` of tuple[int, ...].
    kinds = {field: get_origin(kind) or kind for field, kind in get_type_hints(SafetyInputs).items()}
    values = {field: _BASE[kinds[field]][0] for field in SafetyInputs._fields}
    values[name] = _BASE[kinds[name]][1]
    inputs = safety_inputs(**values)
    assert type(inputs) is SafetyInputs
    assert inputs._asdict() == values
