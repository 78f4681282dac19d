"""Synthesised H-infinity controllers, stored as continuous matrices in `hinf_design.json`.

`hinf.py` (design time, python-control + slycot) writes the file; this module reads it with the
standard library and numpy only, so the controller process never needs slycot.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from controller.errors import ConfigurationError

DESIGN_FILE = Path(__file__).with_name("hinf_design.json")


@dataclass(frozen=True, slots=True)
class StoredHinfController:
    """Continuous K(s) = C (sI - A)^-1 B + D: torque error in N m -> motor velocity in rad/s."""

    stiffness_nm_per_rad: float
    gamma: float
    integrator_shift_rad_per_s: float
    A: tuple[tuple[float, ...], ...]
    B: tuple[float, ...]
    C: tuple[float, ...]
    D: float

    def __post_init__(self) -> None:
        n = len(self.A)
        if any(len(row) != n for row in self.A) or len(self.B) != n or len(self.C) != n:
            raise ConfigurationError(f"stored H-infinity controller: inconsistent shapes (order {n})")
        values = [v for row in self.A for v in row] + [*self.B, *self.C, self.D]
        if not all(math.isfinite(v) for v in values):
            raise ConfigurationError("stored H-infinity controller: non-finite matrix entry")

    @property
    def order(self) -> int:
        return len(self.A)

    def to_dict(self) -> dict[str, Any]:
        return {
            "stiffness_nm_per_rad": self.stiffness_nm_per_rad,
            "gamma": self.gamma,
            "integrator_shift_rad_per_s": self.integrator_shift_rad_per_s,
            "A": [list(r) for r in self.A],
            "B": list(self.B),
            "C": list(self.C),
            "D": self.D,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> StoredHinfController:
        try:
            return cls(
                stiffness_nm_per_rad=float(d["stiffness_nm_per_rad"]),
                gamma=float(d["gamma"]),
                integrator_shift_rad_per_s=float(d["integrator_shift_rad_per_s"]),
                A=tuple(tuple(float(v) for v in row) for row in d["A"]),
                B=tuple(float(v) for v in d["B"]),
                C=tuple(float(v) for v in d["C"]),
                D=float(d["D"]),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigurationError(f"stored H-infinity controller malformed: {exc}") from exc


def load_designs(path: Path = DESIGN_FILE) -> dict[int, StoredHinfController]:
    """Designs by spring number (1, 2, 3)."""
    try:
        raw = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigurationError(f"H-infinity design file {path}: {exc}") from exc
    designs = raw.get("designs") if isinstance(raw, dict) else None
    if not isinstance(designs, dict):
        raise ConfigurationError(f"H-infinity design file {path}: no 'designs' table")
    return {int(k): StoredHinfController.from_dict(v) for k, v in designs.items()}


def load_design(spring_number: int, path: Path = DESIGN_FILE) -> StoredHinfController:
    designs = load_designs(path)
    if spring_number not in designs:
        raise ConfigurationError(
            f"spring={spring_number}: no synthesised H-infinity controller in {path.name} "
            f"(have {sorted(designs)})"
        )
    return designs[spring_number]
