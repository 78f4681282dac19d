"""Checked access to command arguments, for command handlers.

Each helper raises CommandRejected naming the field and the limit it broke, so a handler can be
written as straight-line code and the clinician reads exactly what was wrong.
"""

from __future__ import annotations

import math
from enum import Enum
from typing import Any, TypeVar

from controller.contract.errors import CommandRejected

E = TypeVar("E", bound=Enum)


def number(args: dict[str, Any], name: str, *, minimum: float, maximum: float, unit: str = "") -> float:
    """A finite number within [minimum, maximum]."""
    value = args.get(name)
    if value is None:
        raise CommandRejected(f"{name}: missing", field=name)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise CommandRejected(f"{name}: must be a number, not {type(value).__name__}", field=name)
    number_ = float(value)
    if not math.isfinite(number_):
        raise CommandRejected(f"{name}: non-finite value refused", field=name)
    if not minimum <= number_ <= maximum:
        suffix = f" {unit}" if unit else ""
        limits = f"[{minimum:g}, {maximum:g}]{suffix}"
        raise CommandRejected(f"{name}={number_:g}{suffix} outside {limits}", field=name)
    return number_


def integer(args: dict[str, Any], name: str, *, minimum: int, maximum: int) -> int:
    value = args.get(name)
    if value is None:
        raise CommandRejected(f"{name}: missing", field=name)
    if isinstance(value, bool) or not isinstance(value, int):
        raise CommandRejected(f"{name}: must be an integer, not {type(value).__name__}", field=name)
    if not minimum <= value <= maximum:
        raise CommandRejected(f"{name}={value} outside [{minimum}, {maximum}]", field=name)
    return value


def text(args: dict[str, Any], name: str, *, max_length: int = 200) -> str:
    value = args.get(name)
    if not isinstance(value, str):
        raise CommandRejected(f"{name}: missing or not a string", field=name)
    if len(value) > max_length:
        raise CommandRejected(f"{name}: longer than {max_length} characters", field=name)
    return value


def choice(args: dict[str, Any], name: str, enum: type[E]) -> E:
    value = args.get(name)
    for member in enum:
        if member.value == value:
            return member
    allowed = ", ".join(str(m.value) for m in enum)
    raise CommandRejected(f"{name}={value!r} is not one of: {allowed}", field=name)
