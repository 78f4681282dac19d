"""Every telemetry channel has its unit, and a consumer's channel list is checked at import."""

from __future__ import annotations

import pytest

from controller.contract.errors import ConfigurationError
from controller.contract.messages import TELEMETRY_UNITS, TelemetrySample, channels


def test_every_channel_has_a_unit() -> None:
    assert tuple(TELEMETRY_UNITS) == TelemetrySample.field_names()
    assert TELEMETRY_UNITS["measured_torque_nm"] == "N m"
    assert TELEMETRY_UNITS["motor_velocity_rpm"] == "rpm"


def test_an_unknown_channel_is_refused() -> None:
    assert channels("t_s", "knee_angle_rad") == ("t_s", "knee_angle_rad")
    with pytest.raises(ConfigurationError, match="knee_angle_deg"):
        channels("t_s", "knee_angle_deg")


def test_a_sample_round_trips_as_a_row() -> None:
    row = tuple(0 if unit else "" for unit in TELEMETRY_UNITS.values())
    assert TelemetrySample.from_row(row).to_row() == row
