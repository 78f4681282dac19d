"""`telemetry_sample` hands the tick's channels to the record's builder positionally: each keyword
lands in its own field."""

from __future__ import annotations

import dataclasses
from typing import Any

import pytest

from controller.link.messages import TelemetrySample
from controller.runtime import telemetry_sample

#: One value for every field of a type, and a second one that only the field under test gets.
_BASE: dict[str, tuple[Any, Any]] = {
    "float": (0.25, 7.5),
    "int": (3, 11),
    "bool": (False, True),
    "str": ("a", "b"),
}


@pytest.mark.parametrize("name", TelemetrySample.field_names())
def test_each_keyword_lands_in_its_own_field(name: str) -> None:
    kinds = {f.name: f.type for f in dataclasses.fields(TelemetrySample)}
    values = {field: _BASE[str(kinds[field])][0] for field in kinds}
    values[name] = _BASE[str(kinds[name])][1]
    sample = telemetry_sample(**values)
    assert type(sample) is TelemetrySample
    assert dataclasses.asdict(sample) == values
