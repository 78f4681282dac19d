"""Stored spring calibrations: one JSON file per spring in the calibration directory.

The fields are those of controller.control.sensing.SpringCalibration, so the controller loads the
file straight into the dataclass (which re-checks every value).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

from controller.control.sensing import SpringCalibration
from controller.errors import CalibrationError, ConfigurationError

FORMAT_VERSION = 1


def calibration_path(directory: Path, spring_number: int) -> Path:
    if spring_number not in (1, 2, 3):
        raise ConfigurationError(f"spring={spring_number}: must be 1, 2 or 3 (CEP 2015 Table 2)")
    return directory / f"spring-{spring_number}.json"


def save_calibration(
    calibration: SpringCalibration, directory: Path, spring_number: int, *, source: str = ""
) -> Path:
    """Write atomically (temporary file + rename) so a reader never sees half a file."""
    path = calibration_path(directory, spring_number)
    directory.mkdir(parents=True, exist_ok=True)
    content: dict[str, Any] = {"format": FORMAT_VERSION, "spring": spring_number, "source": source}
    content.update(asdict(calibration))
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(content, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return path


def load_calibration(directory: Path, spring_number: int) -> SpringCalibration:
    """The stored calibration of a spring; CalibrationError naming the field when it is unusable."""
    path = calibration_path(directory, spring_number)
    try:
        content = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CalibrationError(f"{path}: no calibration stored for spring {spring_number}") from None
    except json.JSONDecodeError as exc:
        raise CalibrationError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(content, dict) or content.get("format") != FORMAT_VERSION:
        raise CalibrationError(f"{path}: format must be {FORMAT_VERSION}")
    if content.get("spring") != spring_number:
        raise CalibrationError(f"{path}: spring={content.get('spring')}, expected {spring_number}")
    values: dict[str, Any] = {}
    for f in fields(SpringCalibration):
        if f.name not in content:
            raise CalibrationError(f"{path}: field {f.name} missing")
        v = content[f.name]
        if f.name.endswith("_counts"):
            if not isinstance(v, int) or isinstance(v, bool):
                raise CalibrationError(f"{path}: {f.name}={v!r} must be an integer")
        elif not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(v):
            raise CalibrationError(f"{path}: {f.name}={v!r} must be a finite number")
        values[f.name] = v
    return SpringCalibration(**values)
