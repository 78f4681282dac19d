from __future__ import annotations

from pathlib import Path

import pytest

from controller.errors import ConfigurationError
from controller.settings import CanSettings, ControllerSettings, SimulatorSettings, load


def test_defaults_are_safe() -> None:
    settings = load(ControllerSettings)
    assert settings.torque_limit_nm <= 15.0
    assert settings.loop_rate_hz == 200.0


def test_torque_limit_above_device_refused_with_field_and_limit(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("GENU_TORQUE_LIMIT_NM", "20")
    with pytest.raises(ConfigurationError) as info:
        load(ControllerSettings)
    assert "torque_limit_nm" in str(info.value) and "15" in str(info.value)


def test_non_finite_and_out_of_range_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("GENU_LOOP_RATE_HZ", "5000")
    with pytest.raises(ConfigurationError, match="loop_rate_hz"):
        load(ControllerSettings)
    monkeypatch.setenv("GENU_LOOP_RATE_HZ", "nan")
    with pytest.raises(ConfigurationError, match="loop_rate_hz"):
        load(ControllerSettings)


def test_knee_range_must_sit_inside_device_range() -> None:
    with pytest.raises(ConfigurationError, match="device range"):
        load(ControllerSettings, knee_min_rad=-0.5)


def test_config_file_read_and_environment_wins(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    config = tmp_path / "genu.toml"
    config.write_text('torque_limit_nm = 12.0\nloop_rate_hz = 1000.0\n')
    monkeypatch.setenv("GENU_CONFIG", str(config))
    monkeypatch.setenv("GENU_LOOP_RATE_HZ", "500")
    settings = load(ControllerSettings)
    assert settings.torque_limit_nm == 12.0
    assert settings.loop_rate_hz == 500.0


def test_unknown_key_in_config_file_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    config = tmp_path / "genu.toml"
    config.write_text("torque_limt_nm = 12.0\n")
    monkeypatch.setenv("GENU_CONFIG", str(config))
    with pytest.raises(ConfigurationError, match="torque_limt_nm"):
        load(ControllerSettings)


def test_can_settings_from_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("GENU_CAN_INTERFACE", "socketcan")
    monkeypatch.setenv("GENU_CAN_CHANNEL", "can0")
    monkeypatch.setenv("GENU_CAN_NODE_ID", "5")
    can = load(CanSettings)
    assert (can.interface, can.channel, can.node_id) == ("socketcan", "can0", 5)


def test_simulator_listens_on_loopback_only() -> None:
    with pytest.raises(ConfigurationError, match="loopback"):
        load(SimulatorSettings, host="0.0.0.0")
