"""ASSIST on the link: start assist-as-needed on the session's schedule, freeze, resume, reset or
stop it; every value re-checked here."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from controller import commands
from controller.assist.assist_as_needed import AssistAsNeeded, AssistSettings, PhaseBounds
from controller.control.impedance import MAX_STIFFNESS_NM_PER_RAD
from controller.control.schedule import StiffnessSchedule
from controller.errors import CommandRejected


def parse_start(args: Mapping[str, Any], schedule: StiffnessSchedule) -> AssistAsNeeded:
    """{action: start, bounds: [[min, max] per phase], forgetting, error_gain_nm_per_rad2,
    max_step_nm_per_rad}: the bounds hold each phase's present stiffness."""
    raw = args.get("bounds")
    if not isinstance(raw, list) or not raw:
        raise CommandRejected("bounds: a [min, max] pair per phase is required", field="bounds")
    bounds: list[PhaseBounds] = []
    for i, pair in enumerate(raw):
        if not isinstance(pair, list | tuple) or len(pair) != 2:
            raise CommandRejected(f"bounds[{i}]: a [min, max] pair is required", field="bounds")
        low, high = (
            commands.number({"v": v}, "v", low=0.0, high=MAX_STIFFNESS_NM_PER_RAD, unit="N m/rad")
            for v in pair
        )
        bounds.append(PhaseBounds(low, high))
    settings: dict[str, float] = {}
    for name, low, high, unit in (
        ("forgetting", 0.5, 1.0, ""),
        ("error_gain_nm_per_rad2", 0.0, 5000.0, "N m/rad per rad"),
        ("max_step_nm_per_rad", 0.1, 50.0, "N m/rad"),
    ):
        value = commands.optional_number(args, name, low=low, high=high, unit=unit)
        if value is not None:
            settings[name] = value
    return AssistAsNeeded(schedule, tuple(bounds), AssistSettings(**settings))
