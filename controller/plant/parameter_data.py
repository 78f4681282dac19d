"""The simulated orthosis' parameter set as data: plant_parameters.json, each value with its unit,
its source (datasheet, paper, literature, calibrated, model) and the reference behind it.

`load_parameter_data` reads and checks a file once: every section and name the plant expects is
there and nothing else, every value a finite number, every source one of `Provenance`, every
reference non-empty. The ranges are checked where the values are used, by the parameter
dataclasses (controller.plant.parameters), so a file passes both or is refused, naming the field.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from importlib import resources
from pathlib import Path

from controller.errors import ConfigurationError

FORMAT = "genu plant parameters 1"
PACKAGED_NAME = "plant_parameters.json"
_ENTRY_KEYS = frozenset({"value", "unit", "source", "reference"})


class Provenance(StrEnum):
    DATASHEET = "datasheet"  # Maxon RE 40 148867, EPOS 24/5
    PAPER = "paper"  # CEP 2015, ICAR, Kong 2009
    LITERATURE = "literature"  # anthropometry, joint physiology
    CALIBRATED = "calibrated"  # fitted to the papers' figures (docs/plant-calibration.md)
    MODEL = "model"  # a choice of the simulation itself (smoothing, contact stiffness, step)


@dataclass(frozen=True, slots=True)
class ParameterEntry:
    value: float
    unit: str
    source: Provenance
    reference: str


@dataclass(frozen=True, slots=True)
class ParameterData:
    """The checked contents of a parameter file: section -> name -> entry."""

    origin: str
    sections: Mapping[str, Mapping[str, ParameterEntry]]

    def entry(self, section: str, name: str) -> ParameterEntry:
        try:
            return self.sections[section][name]
        except KeyError:
            raise ConfigurationError(f"{self.origin}: no parameter {section}.{name}") from None

    def value(self, section: str, name: str) -> float:
        return self.entry(section, name).value

    def values(self, section: str) -> dict[str, float]:
        return {name: e.value for name, e in self.sections[section].items()}


def _entry(origin: str, where: str, raw: object) -> ParameterEntry:
    if not isinstance(raw, dict):
        raise ConfigurationError(f"{origin}: {where} must be an object with {sorted(_ENTRY_KEYS)}")
    keys = set(raw)
    if keys != _ENTRY_KEYS:
        missing, extra = sorted(_ENTRY_KEYS - keys), sorted(keys - _ENTRY_KEYS)
        raise ConfigurationError(f"{origin}: {where}: missing {missing}, unknown {extra}")
    value = raw["value"]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigurationError(f"{origin}: {where}.value={value!r}: must be a finite number")
    try:
        source = Provenance(raw["source"])
    except ValueError:
        allowed = ", ".join(p.value for p in Provenance)
        raise ConfigurationError(
            f"{origin}: {where}.source={raw['source']!r}: must be one of {allowed}"
        ) from None
    for key in ("unit", "reference"):
        text = raw[key]
        if not isinstance(text, str) or not text.strip():
            raise ConfigurationError(f"{origin}: {where}.{key}: must be a non-empty string")
    return ParameterEntry(float(value), raw["unit"], source, raw["reference"])


def parse_parameter_data(
    raw: object, expected: Mapping[str, frozenset[str]], origin: str = "parameters"
) -> ParameterData:
    """Check a decoded file against the sections and names the plant expects."""
    if not isinstance(raw, dict):
        raise ConfigurationError(f"{origin}: must be a JSON object")
    if raw.get("format") != FORMAT:
        raise ConfigurationError(f"{origin}: format={raw.get('format')!r}: must be {FORMAT!r}")
    sections: dict[str, dict[str, ParameterEntry]] = {}
    unknown = sorted(set(raw) - set(expected) - {"format", "description"})
    if unknown:
        raise ConfigurationError(f"{origin}: unknown section(s) {unknown}")
    for section, names in expected.items():
        body = raw.get(section)
        if not isinstance(body, dict):
            raise ConfigurationError(f"{origin}: section {section!r} missing or not an object")
        missing, extra = sorted(names - set(body)), sorted(set(body) - names)
        if missing or extra:
            raise ConfigurationError(f"{origin}: {section}: missing {missing}, unknown {extra}")
        sections[section] = {name: _entry(origin, f"{section}.{name}", body[name]) for name in sorted(names)}
    return ParameterData(origin, sections)


def load_parameter_data(expected: Mapping[str, frozenset[str]], path: Path | None = None) -> ParameterData:
    """Read and check a parameter file (default: the packaged plant_parameters.json)."""
    if path is None:
        text = resources.files("controller.plant").joinpath(PACKAGED_NAME).read_text(encoding="utf-8")
        origin = PACKAGED_NAME
    else:
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigurationError(f"{path}: cannot be read ({exc.strerror})") from None
        origin = str(path)
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigurationError(f"{origin}: not JSON ({exc.msg}, line {exc.lineno})") from None
    return parse_parameter_data(raw, expected, origin)
