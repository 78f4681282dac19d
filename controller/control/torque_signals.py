"""Desired-torque generators for torque tracking and bandwidth tests (CEP 2015 sec. 5.1).

Sine (Fig. 19: 6 N m at 0.1 Hz), up-down linear chirp (Fig. 14: 5 N m, 0 -> 20 -> 0 Hz in 20 s,
repeated 4 times) and step. Time is measured from the start of the test.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from controller.contract.limits import LIMITS
from controller.errors import CommandRejected
from controller.settings import DEVICE_TORQUE_LIMIT_NM

MAX_SIGNAL_FREQUENCY_HZ = LIMITS.torque_signal_frequency_hz.high


def _check(value: float, field: str, lo: float, hi: float, unit: str) -> None:
    if not (math.isfinite(value) and lo <= value <= hi):
        raise CommandRejected(f"{field}={value}: must be finite, within [{lo}, {hi}] {unit}", field=field)


@dataclass(frozen=True, slots=True)
class SineTorque:
    amplitude_nm: float
    frequency_hz: float
    offset_nm: float = 0.0

    def __post_init__(self) -> None:
        _check(self.amplitude_nm, "amplitude_nm", 0.0, DEVICE_TORQUE_LIMIT_NM, "N m")
        _check(self.frequency_hz, "frequency_hz", 0.0, MAX_SIGNAL_FREQUENCY_HZ, "Hz")
        _check(
            abs(self.offset_nm) + self.amplitude_nm,
            "offset_nm",
            0.0,
            DEVICE_TORQUE_LIMIT_NM,
            "N m (with amplitude)",
        )

    def value(self, t_s: float) -> float:
        return self.offset_nm + self.amplitude_nm * math.sin(2.0 * math.pi * self.frequency_hz * t_s)

    def finished(self, t_s: float) -> bool:
        return False


@dataclass(frozen=True, slots=True)
class ChirpTorque:
    """Linear sweep f0 -> f1 over half the sweep, back to f0 over the other half, `repeats` times."""

    amplitude_nm: float = 5.0
    start_frequency_hz: float = 0.0
    peak_frequency_hz: float = 20.0
    sweep_s: float = 20.0
    repeats: int = 4

    def __post_init__(self) -> None:
        _check(self.amplitude_nm, "amplitude_nm", 0.0, DEVICE_TORQUE_LIMIT_NM, "N m")
        _check(self.start_frequency_hz, "start_frequency_hz", 0.0, MAX_SIGNAL_FREQUENCY_HZ, "Hz")
        _check(self.peak_frequency_hz, "peak_frequency_hz", 0.0, MAX_SIGNAL_FREQUENCY_HZ, "Hz")
        _check(self.sweep_s, "sweep_s", 0.1, 600.0, "s")
        if not (isinstance(self.repeats, int) and 1 <= self.repeats <= 100):
            raise CommandRejected(f"repeats={self.repeats}: must be an integer in [1, 100]", field="repeats")

    def frequency_hz(self, t_s: float) -> float:
        if self.finished(t_s) or t_s < 0.0:
            return 0.0
        h = self.sweep_s / 2.0
        tau = t_s % self.sweep_s
        f0, f1 = self.start_frequency_hz, self.peak_frequency_hz
        return f0 + (f1 - f0) * (tau / h if tau <= h else (self.sweep_s - tau) / h)

    def value(self, t_s: float) -> float:
        if t_s >= self.sweep_s * self.repeats or t_s < 0.0:  # finished, or not started
            return 0.0
        h = self.sweep_s / 2.0
        tau = t_s % self.sweep_s
        f0, f1 = self.start_frequency_hz, self.peak_frequency_hz
        slope = (f1 - f0) / h
        if tau <= h:
            phase = f0 * tau + 0.5 * slope * tau * tau
        else:
            u = tau - h
            phase = f0 * h + 0.5 * slope * h * h + f1 * u - 0.5 * slope * u * u
        return self.amplitude_nm * math.sin(2.0 * math.pi * phase)

    def finished(self, t_s: float) -> bool:
        return t_s >= self.sweep_s * self.repeats


@dataclass(frozen=True, slots=True)
class StepTorque:
    amplitude_nm: float
    start_s: float = 0.0

    def __post_init__(self) -> None:
        _check(self.amplitude_nm, "amplitude_nm", -DEVICE_TORQUE_LIMIT_NM, DEVICE_TORQUE_LIMIT_NM, "N m")
        _check(self.start_s, "start_s", 0.0, 600.0, "s")

    def value(self, t_s: float) -> float:
        return self.amplitude_nm if t_s >= self.start_s else 0.0

    def finished(self, t_s: float) -> bool:
        return False


TorqueSignal = SineTorque | ChirpTorque | StepTorque


_SIGNAL_TYPES: dict[str, type[SineTorque] | type[ChirpTorque] | type[StepTorque]] = {
    "sine": SineTorque,
    "chirp": ChirpTorque,
    "step": StepTorque,
}


def signal_to_dict(sig: TorqueSignal) -> dict[str, object]:
    """Plain JSON-able form for the link: {"kind": "sine", "amplitude_nm": ..., ...}."""
    kind = next(k for k, cls in _SIGNAL_TYPES.items() if isinstance(sig, cls))
    out: dict[str, object] = {"kind": kind}
    out.update({name: getattr(sig, name) for name in type(sig).__dataclass_fields__})
    return out


def signal_from_dict(data: Mapping[str, object]) -> TorqueSignal:
    """Inverse of `signal_to_dict`; refusals name the field."""
    if not isinstance(data, Mapping):
        raise CommandRejected("signal: must be an object with a 'kind'", field="signal")
    kind = data.get("kind")
    cls = _SIGNAL_TYPES.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise CommandRejected(
            f"signal.kind={kind!r}: must be one of {sorted(_SIGNAL_TYPES)}", field="signal.kind"
        )
    allowed = set(cls.__dataclass_fields__)
    extra = set(data) - allowed - {"kind"}
    if extra:
        name = sorted(extra)[0]
        raise CommandRejected(f"signal.{name}: unknown field for a {kind} signal", field=f"signal.{name}")
    kwargs: dict[str, Any] = {}
    for name in allowed:
        if name not in data:
            continue
        value = data[name]
        expected_int = name == "repeats"
        if isinstance(value, bool) or not isinstance(value, int if expected_int else int | float):
            raise CommandRejected(f"signal.{name}={value!r}: must be a number", field=f"signal.{name}")
        kwargs[name] = value if expected_int else float(value)
    try:
        return cls(**kwargs)
    except TypeError as exc:  # a required field is missing
        raise CommandRejected(f"signal: {exc}", field="signal") from None
    except CommandRejected as exc:
        raise CommandRejected(f"signal.{exc.reason}", field=f"signal.{exc.field}") from None
