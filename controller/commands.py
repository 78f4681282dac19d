"""Parse the arguments of link commands into the controller's own types, refusing bad input.

Every value arriving on the link is checked again here, whatever the backend already checked:
non-finite or out-of-range values raise CommandRejected naming the field and the limit; nothing is
silently clamped.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from enum import StrEnum
from typing import Any, TypeVar

from controller.contract.limits import LIMITS
from controller.control.impedance import ImpedanceParameters
from controller.control.torque_signals import ChirpTorque, SineTorque, StepTorque, TorqueSignal
from controller.errors import CommandRejected
from controller.safety.limits import PatientLimits


def number(args: Mapping[str, Any], name: str, *, low: float, high: float, unit: str) -> float:
    value = args.get(name)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise CommandRejected(f"{name}: a number in [{low}, {high}] {unit} is required", field=name)
    value = float(value)
    if not (math.isfinite(value) and low <= value <= high):
        raise CommandRejected(f"{name}={value}: must be finite, within [{low}, {high}] {unit}", field=name)
    return value


def optional_number(
    args: Mapping[str, Any], name: str, *, low: float, high: float, unit: str
) -> float | None:
    if args.get(name) is None:
        return None
    return number(args, name, low=low, high=high, unit=unit)


E = TypeVar("E", bound=StrEnum)


def enum_value(args: Mapping[str, Any], name: str, kind: type[E]) -> E:
    raw = args.get(name)
    try:
        return kind(str(raw))
    except ValueError:
        allowed = ", ".join(m.value for m in kind)
        raise CommandRejected(f"{name}={raw!r}: must be one of {allowed}", field=name) from None


def optional_enum_value(args: Mapping[str, Any], name: str, kind: type[E], default: E) -> E:
    """`enum_value`, with `default` when the field is absent or null."""
    if args.get(name) is None:
        return default
    return enum_value(args, name, kind)


def torque_signal(args: Mapping[str, Any]) -> TorqueSignal:
    """{"kind": "sine"|"chirp"|"step", ...the generator's fields}."""
    spec = args.get("signal")
    if not isinstance(spec, Mapping):
        raise CommandRejected("signal: an object with kind sine, chirp or step is required", field="signal")
    kind = spec.get("kind")
    fields = {k: v for k, v in spec.items() if k != "kind"}
    for key, value in fields.items():
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise CommandRejected(f"signal.{key}={value!r}: must be a number", field=f"signal.{key}")
    try:
        if kind == "sine":
            return SineTorque(**fields)
        if kind == "chirp":
            if "repeats" in fields:
                fields["repeats"] = int(fields["repeats"])
            return ChirpTorque(**fields)
        if kind == "step":
            return StepTorque(**fields)
    except TypeError as exc:
        raise CommandRejected(f"signal: {exc}", field="signal") from None
    raise CommandRejected(f"signal.kind={kind!r}: must be sine, chirp or step", field="signal.kind")


def impedance(args: Mapping[str, Any]) -> ImpedanceParameters:
    # The generous bounds here only keep garbage out; ImpedanceParameters applies the device limits.
    return ImpedanceParameters(
        number(args, "stiffness_nm_per_rad", low=0.0, high=1e6, unit="N m/rad"),
        number(args, "damping_nm_s_per_rad", low=0.0, high=1e6, unit="N m s/rad"),
    )


def patient_limits(args: Mapping[str, Any]) -> PatientLimits:
    return PatientLimits(
        torque_limit_nm=optional_number(
            args, "torque_limit_nm", low=0.0, high=LIMITS.torque_limit_nm.high, unit="N m"
        ),
        knee_min_rad=optional_number(args, "knee_min_rad", low=-0.5, high=2.5, unit="rad"),
        knee_max_rad=optional_number(args, "knee_max_rad", low=-0.5, high=2.5, unit="rad"),
        knee_speed_limit_rad_per_s=optional_number(
            args, "knee_speed_limit_rad_per_s", low=0.0, high=10.0, unit="rad/s"
        ),
    )
