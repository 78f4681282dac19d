"""genu fit-plant's machinery, on a stand-in for the figure set (the real set takes about 20 s of
CPU per evaluation; the fit is run offline and its report is in docs/plant-calibration.md)."""

from __future__ import annotations

import io
import math
import time
from pathlib import Path

import pytest

from controller.identify import plant_fit
from controller.identify.plant_fit import FIT_BOUNDS, Evaluation, with_drive, write_parameter_file
from controller.plant.parameter_data import Provenance, load_parameter_data
from controller.plant.parameters import DATA_FIELDS, parameters_from_file


def test_with_drive_changes_only_the_named_fields() -> None:
    plant = with_drive({"velocity_ki_a_per_rad": 7.0})
    assert plant.drive.velocity_ki_a_per_rad == 7.0
    assert plant.drive.velocity_kp_a_per_rad_s == with_drive({}).drive.velocity_kp_a_per_rad_s
    assert set(FIT_BOUNDS) <= set(type(plant.drive).__dataclass_fields__)


def test_cost_is_the_sum_of_squared_log_ratios() -> None:
    e = Evaluation({}, (("a", 1.0, 2.0), ("b", 2.0, 1.0), ("c", 3.0, 3.3)))
    assert e.cost == pytest.approx(2 * math.log(2.0) ** 2 + math.log(1.1) ** 2)
    assert e.within_15_percent == 1
    assert Evaluation({}, (("a", 1.0, 0.0),)).cost == math.inf  # a figure lost is never a fit


def test_fit_moves_towards_the_figures_within_its_bounds_and_its_time(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # Stand-in: one figure that wants k_i = 6 A/rad; the fit starts from the stored 1.5.
    def fake(values: dict[str, float], pool: object = None) -> Evaluation:
        return Evaluation(dict(values), (("k_i", 6.0, values["velocity_ki_a_per_rad"]),))

    monkeypatch.setattr(plant_fit, "evaluate", fake)
    seen: list[int] = []
    stored, best, n = plant_fit.fit(
        200, None, on_evaluation=lambda s, b, k: seen.append(k), log=io.StringIO()
    )
    assert stored.values["velocity_ki_a_per_rad"] == pytest.approx(1.5)
    assert best.values["velocity_ki_a_per_rad"] == pytest.approx(6.0, rel=0.05)
    for name, bound in FIT_BOUNDS.items():
        assert bound.low * 0.999 <= best.values[name] <= bound.high * 1.001
    assert seen == list(range(1, n + 1))
    # A time bound already passed stops after the first (stored) evaluation, and says so.
    log = io.StringIO()
    _, _, n = plant_fit.fit(200, None, deadline_s=time.monotonic() - 1.0, log=log)
    assert n == 1 and "time bound" in log.getvalue()


def test_a_fitted_set_is_written_as_a_parameter_file_the_plant_loads(tmp_path: Path) -> None:
    path = tmp_path / "fitted.json"
    write_parameter_file({"velocity_ki_a_per_rad": 6.5, "velocity_filter_hz": 90.0}, path, "fit of today")
    plant = parameters_from_file(path)
    assert (plant.drive.velocity_ki_a_per_rad, plant.drive.velocity_filter_hz) == (6.5, 90.0)
    entry = load_parameter_data(DATA_FIELDS, path).entry("drive", "velocity_ki_a_per_rad")
    assert entry.source is Provenance.CALIBRATED and entry.reference == "fit of today"
