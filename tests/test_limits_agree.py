"""One definition of each limit: the contract's values are what the backend's schema publishes, what
the console compiles in (frontend/openapi.json) and what the controller enforces on its own."""

from __future__ import annotations

import itertools
import json
import math
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from backend.app import create_app
from backend.limits import LimitsOut, patient_limits
from backend.settings import BackendSettings
from controller import commands
from controller.contract.errors import CommandRejected, ConfigurationError
from controller.contract.limits import LIMITS, Limit
from controller.contract.orthosis import ORTHOSIS
from controller.control.impedance import ImpedanceParameters
from controller.control.schedule import StiffnessSchedule
from controller.control.torque_signals import ChirpTorque, SineTorque
from controller.settings import ControllerSettings, load

ROOT = Path(__file__).resolve().parents[1]

#: (schema, property) -> the contract's limit of that field.
SCHEMA_FIELDS: dict[tuple[str, str], Limit] = {
    ("Phase", "stiffness_nm_per_rad"): LIMITS.stiffness_nm_per_rad,
    ("Phase", "damping_nm_s_per_rad"): LIMITS.damping_nm_s_per_rad,
    ("Phase", "transition_s"): LIMITS.transition_s,
    ("ImpedanceChange", "stiffness_nm_per_rad"): LIMITS.stiffness_nm_per_rad,
    ("ImpedanceChange", "damping_nm_s_per_rad"): LIMITS.damping_nm_s_per_rad,
    ("PatientIn", "torque_limit_nm"): LIMITS.torque_limit_nm,
    ("SineSignal", "frequency_hz"): LIMITS.torque_signal_frequency_hz,
    ("ChirpSignal", "start_frequency_hz"): LIMITS.torque_signal_frequency_hz,
    ("SineSignal", "amplitude_nm"): LIMITS.torque_amplitude_nm,
    ("ChirpSignal", "amplitude_nm"): LIMITS.torque_amplitude_nm,
    ("TestIn", "gain"): LIMITS.characterization_gain,
}


def _bounds(prop: dict[str, Any]) -> dict[str, Any]:
    for option in prop.get("anyOf", [prop]):
        if option.get("type") in {"number", "integer"}:
            return dict(option)
    raise AssertionError(f"no numeric schema in {prop}")


@pytest.fixture(scope="module")
def backend() -> Iterator[tuple[dict[str, dict[str, Any]], LimitsOut]]:
    with tempfile.TemporaryDirectory() as tmp:
        app = create_app(BackendSettings(db_path=Path(tmp) / "schema.sqlite"))
        try:
            # No controller: GET /api/limits serves the configuration's defaults.
            yield app.openapi()["components"]["schemas"], patient_limits(app.state.services)
        finally:
            app.state.services.store.close()


@pytest.fixture(scope="module")
def schemas(backend: tuple[dict[str, dict[str, Any]], LimitsOut]) -> dict[str, dict[str, Any]]:
    return backend[0]


@pytest.fixture(scope="module")
def console_schemas() -> dict[str, dict[str, Any]]:
    found: dict[str, dict[str, Any]] = json.loads((ROOT / "frontend" / "openapi.json").read_text())[
        "components"
    ]["schemas"]
    return found


@pytest.mark.parametrize("which", ["backend", "console"])
@pytest.mark.parametrize(("schema", "prop"), list(SCHEMA_FIELDS))
def test_the_schema_publishes_the_contracts_limit(
    which: str,
    schema: str,
    prop: str,
    schemas: dict[str, dict[str, Any]],
    console_schemas: dict[str, dict[str, Any]],
) -> None:
    limit = SCHEMA_FIELDS[schema, prop]
    bounds = _bounds((schemas if which == "backend" else console_schemas)[schema]["properties"][prop])
    assert bounds["maximum"] == limit.high
    low = bounds.get("exclusiveMinimum", bounds.get("minimum"))
    # A field may start above the contract's floor (a sine needs some frequency), never below it.
    assert low is not None and low >= limit.low
    if low == limit.low and limit.low_exclusive:
        assert "exclusiveMinimum" in bounds


def test_the_schedule_and_the_knee_range_follow_the_contract(schemas: dict[str, dict[str, Any]]) -> None:
    assert schemas["ScheduleCreate"]["properties"]["phases"]["maxItems"] == LIMITS.schedule_phases_max
    knee = _bounds(schemas["PatientIn"]["properties"]["knee_min_deg"])
    # The form's degrees are rounded inwards to 0.1 deg: inside the contract's range, within 0.1 deg.
    low_deg, high_deg = math.degrees(LIMITS.knee_angle_rad.low), math.degrees(LIMITS.knee_angle_rad.high)
    assert low_deg <= knee["minimum"] < low_deg + 0.1
    assert high_deg - 0.1 < knee["maximum"] <= high_deg
    equilibrium = _bounds(schemas["Phase"]["properties"]["equilibrium_angle_deg"])
    assert (equilibrium["minimum"], equilibrium["maximum"]) == (knee["minimum"], knee["maximum"])


IMPEDANCE = {"stiffness_nm_per_rad": 10.0, "damping_nm_s_per_rad": 0.0}


def test_the_patient_forms_limits_lie_inside_the_contract(
    backend: tuple[dict[str, dict[str, Any]], LimitsOut],
) -> None:
    served = backend[1]
    assert served.source == "defaults"
    assert LIMITS.torque_limit_nm.holds(served.torque_limit_max_nm)
    assert LIMITS.knee_angle_rad.holds(math.radians(served.knee_min_deg))
    assert LIMITS.knee_angle_rad.holds(math.radians(served.knee_max_deg))


def _phase(**change: float) -> dict[str, Any]:
    return {"phases": [{"start_percent": 0.0, "end_percent": 100.0} | IMPEDANCE | change]}


#: The controller's own check of each limit: (at the limit: accepted, just beyond: refused).
def _schedule(name: str) -> Callable[[float], object]:
    return lambda v: StiffnessSchedule.from_dict(_phase(**{name: v}))


CONTROLLER_CHECKS: dict[str, tuple[Limit, Callable[[float], object]]] = {
    "stiffness (schedule)": (LIMITS.stiffness_nm_per_rad, _schedule("stiffness_nm_per_rad")),
    "damping (schedule)": (LIMITS.damping_nm_s_per_rad, _schedule("damping_nm_s_per_rad")),
    "transition (schedule)": (LIMITS.transition_s, _schedule("transition_s")),
    "stiffness (live)": (LIMITS.stiffness_nm_per_rad, lambda v: ImpedanceParameters(v, 0.0)),
    "damping (live)": (LIMITS.damping_nm_s_per_rad, lambda v: ImpedanceParameters(0.0, v)),
    "patient torque limit": (
        LIMITS.torque_limit_nm, lambda v: commands.patient_limits({"torque_limit_nm": v})
    ),
    "sine frequency": (LIMITS.torque_signal_frequency_hz, lambda v: SineTorque(1.0, v)),
    "chirp frequency": (LIMITS.torque_signal_frequency_hz, lambda v: ChirpTorque(peak_frequency_hz=v)),
    "sine amplitude": (LIMITS.torque_amplitude_nm, lambda v: SineTorque(v, 1.0)),
}  # fmt: skip


@pytest.mark.parametrize("name", list(CONTROLLER_CHECKS))
def test_the_controller_enforces_the_contracts_limit(name: str) -> None:
    limit, build = CONTROLLER_CHECKS[name]
    build(limit.high)
    with pytest.raises(CommandRejected):
        build(math.nextafter(limit.high, math.inf) if limit.high >= 1.0 else limit.high * 1.001)


def test_the_schedule_phase_count_is_the_contracts() -> None:
    def phases(n: int) -> dict[str, Any]:
        edges = [100.0 * i / n for i in range(n + 1)]
        return {
            "phases": [
                {"start_percent": a, "end_percent": b} | IMPEDANCE
                for a, b in itertools.pairwise(edges)
            ]
        }

    StiffnessSchedule.from_dict(phases(LIMITS.schedule_phases_max))
    with pytest.raises(CommandRejected, match=f"at most {LIMITS.schedule_phases_max}"):
        StiffnessSchedule.from_dict(phases(LIMITS.schedule_phases_max + 1))


def test_the_controllers_configuration_stays_inside_the_orthosis() -> None:
    load(ControllerSettings, torque_limit_nm=ORTHOSIS.design_torque_nm)
    with pytest.raises(ConfigurationError, match="torque_limit_nm"):
        load(ControllerSettings, torque_limit_nm=ORTHOSIS.design_torque_nm + 0.1)
    with pytest.raises(ConfigurationError, match="knee_speed_limit_rad_per_s"):
        load(ControllerSettings, knee_speed_limit_rad_per_s=ORTHOSIS.knee_speed_limit_rad_per_s + 0.1)
