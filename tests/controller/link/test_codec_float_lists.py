"""The reply check's fast paths (lists of floats: a test's frequency response; plain values in maps:
the status every reply carries) refuse what the item-by-item path refuses, naming the item."""

from __future__ import annotations

import math

import pytest

from controller.errors import CommandRejected
from controller.link import codec


def test_a_long_float_list_is_checked_in_one_pass() -> None:
    calls = 0
    original = codec.check_plain

    def counting(value: object, where: str, depth: int = 0) -> None:
        nonlocal calls
        calls += 1
        original(value, where, depth)

    codec.check_plain = counting  # the recursion goes through the module's name
    try:
        codec.check_plain({"frequency_hz": [0.1 * i for i in range(200)]}, "data")
    finally:
        codec.check_plain = original
    assert calls == 2  # the map and the list, not one call per item


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_non_finite_item_is_named(bad: float) -> None:
    values = [1.0] * 150 + [bad] + [2.0] * 49
    with pytest.raises(CommandRejected) as err:
        codec.check_plain({"phase_deg": values}, "data")
    assert err.value.field == "data.phase_deg[150]"


def test_an_overflowing_sum_of_finite_items_passes() -> None:
    codec.check_plain([1e308, 1e308, -1e308], "data")


def test_mixed_lists_still_check_every_item() -> None:
    with pytest.raises(CommandRejected) as err:
        codec.check_plain([1.0, 2**70], "data")
    assert err.value.field == "data[1]"


@pytest.mark.parametrize("bad", [math.nan, math.inf, 2**70, object()])
def test_a_bad_value_in_a_map_is_named_after_the_fast_checks(bad: object) -> None:
    status = {"state": "ready", "torque_limit_nm": 10.0, "design_check": {"reason": "ok", "margin": bad}}
    with pytest.raises(CommandRejected) as err:
        codec.check_plain({"status": status}, "data")
    assert err.value.field == "data.status.design_check.margin"
