"""The parameter set as data: plant_parameters.json is what the plant runs with, and a file with a
missing name, an unknown source or a value out of its range is refused, naming the field."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from controller.errors import ConfigurationError
from controller.plant.parameter_data import PACKAGED_NAME, Provenance
from controller.plant.parameters import DATA_FIELDS, PARAMETER_DATA, default_parameters, parameters_from_file


def _packaged() -> dict[str, Any]:
    raw: dict[str, Any] = json.loads(
        (Path(__file__).parents[3] / "controller/plant" / PACKAGED_NAME).read_text()
    )
    return raw


def _write(tmp_path: Path, raw: dict[str, Any]) -> Path:
    path = tmp_path / "set.json"
    path.write_text(json.dumps(raw), encoding="utf-8")
    return path


def test_the_defaults_are_the_file_and_every_value_has_a_source() -> None:
    p = default_parameters(2)
    objects = {"spring": p.spring, "drive": p.drive, "leg": p.leg, "plant": p}
    raw = _packaged()
    for section, names in DATA_FIELDS.items():
        for name in names:
            entry = raw[section][name]
            assert getattr(objects[section], name) == entry["value"], (section, name)
            assert PARAMETER_DATA.entry(section, name).source is Provenance(entry["source"])
    assert PARAMETER_DATA.entry("drive", "velocity_kp_a_per_rad_s").source is Provenance.CALIBRATED


def test_a_file_sets_the_plant(tmp_path: Path) -> None:
    raw = _packaged()
    raw["drive"]["velocity_ki_a_per_rad"]["value"] = 7.0
    raw["drive"]["velocity_ki_a_per_rad"]["source"] = "calibrated"
    p = parameters_from_file(_write(tmp_path, raw), spring_number=1)
    assert p.drive.velocity_ki_a_per_rad == 7.0 and p.spring.number == 1
    assert p.drive.velocity_kp_a_per_rad_s == default_parameters().drive.velocity_kp_a_per_rad_s


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda r: r["drive"].pop("gear_efficiency"), r"drive: missing \['gear_efficiency'\]"),
        (lambda r: r["leg"].update(knee_spring={}), r"leg: missing \[\], unknown \['knee_spring'\]"),
        (lambda r: r["drive"]["peak_current_a"].update(source="guess"), "peak_current_a.source='guess'"),
        (lambda r: r["drive"]["peak_current_a"].update(value="10"), "peak_current_a.value='10'"),
        (lambda r: r["leg"]["mass_kg"].update(reference=" "), "mass_kg.reference"),
        (lambda r: r["drive"]["peak_current_a"].update(value=4.0), "peak_current_a=4.0 must be >="),
        (lambda r: r["plant"]["physics_rate_hz"].update(value=100.0), "physics_rate_hz=100.0"),
        (lambda r: r.update(format="other"), "format='other'"),
    ],
)
def test_a_bad_file_is_refused_naming_the_field(tmp_path: Path, change: Any, message: str) -> None:
    raw = _packaged()
    change(raw)
    with pytest.raises(ConfigurationError, match=message):
        parameters_from_file(_write(tmp_path, raw))
