"""Settings of the controller and simulator processes (environment GENU_*, optional TOML file).

The file is named by GENU_CONFIG; environment variables override it. Unsafe values are refused at
start with a message naming the setting and its limit.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, TypeVar

from pydantic import Field, ValidationError, field_validator, model_validator
from pydantic_settings import (
    BaseSettings,
    PydanticBaseSettingsSource,
    SettingsConfigDict,
    TomlConfigSettingsSource,
)

from controller.contract.enums import DriveKind, TorqueControllerKind
from controller.contract.errors import ConfigurationError
from controller.contract.orthosis import ORTHOSIS

# The device's limits are the orthosis description's (controller/contract/orthosis.py).
DEVICE_TORQUE_LIMIT_NM = ORTHOSIS.design_torque_nm
DEVICE_KNEE_MIN_RAD = ORTHOSIS.knee_min_rad
DEVICE_KNEE_MAX_RAD = ORTHOSIS.knee_max_rad
DEVICE_KNEE_SPEED_LIMIT_RAD_PER_S = ORTHOSIS.knee_speed_limit_rad_per_s


def _config_file() -> Path | None:
    name = os.environ.get("GENU_CONFIG")
    return Path(name) if name else None


class _GenuSettings(BaseSettings):
    """Common behaviour: GENU_ prefix, TOML file below the environment."""

    model_config = SettingsConfigDict(env_prefix="GENU_", extra="forbid", frozen=True)

    @classmethod
    def settings_customise_sources(
        cls,
        settings_cls: type[BaseSettings],
        init_settings: PydanticBaseSettingsSource,
        env_settings: PydanticBaseSettingsSource,
        dotenv_settings: PydanticBaseSettingsSource,
        file_secret_settings: PydanticBaseSettingsSource,
    ) -> tuple[PydanticBaseSettingsSource, ...]:
        sources: list[PydanticBaseSettingsSource] = [init_settings, env_settings]
        path = _config_file()
        if path is not None:
            sources.append(TomlConfigSettingsSource(settings_cls, toml_file=path))
        return tuple(sources)


class CanSettings(_GenuSettings):
    """The CAN bus, as python-can configures it."""

    model_config = SettingsConfigDict(env_prefix="GENU_CAN_", extra="forbid", frozen=True)

    interface: str = "remote"
    channel: str = "ws://127.0.0.1:54701/"
    bitrate: int = Field(default=1_000_000, gt=0, le=1_000_000)
    node_id: int = Field(default=1, ge=1, le=127)


class DriveSettings(_GenuSettings):
    """Which drive profile the master and the simulator use (GENU_DRIVE)."""

    drive: DriveKind = DriveKind.EPOS24


class ControllerSettings(_GenuSettings):
    """One controller process, one orthosis."""

    loop_rate_hz: float = Field(default=200.0, ge=100.0, le=1000.0)
    torque_limit_nm: float = Field(default=10.0, gt=0.0)
    knee_min_rad: float = DEVICE_KNEE_MIN_RAD
    knee_max_rad: float = DEVICE_KNEE_MAX_RAD
    knee_speed_limit_rad_per_s: float = Field(default=4.0, gt=0.0)
    torque_controller: TorqueControllerKind = TorqueControllerKind.HINF
    spring: int = Field(default=3, ge=1, le=3)
    calibration_dir: Path = Path("var/calibration")
    link_command_endpoint: str = "tcp://127.0.0.1:5560"
    link_telemetry_endpoint: str = "tcp://127.0.0.1:5561"
    link_estop_endpoint: str = "tcp://127.0.0.1:5562"
    console_timeout_s: float = Field(default=1.0, gt=0.0, le=5.0)
    #: The reference torque sensor of the spring calibration (CEP 2015 sec. 3.1), a CiA 404 node on
    #: the drive's CAN bus (controller/device/torque_sensor.py); 0 = none fitted.
    torque_sensor_node_id: int = Field(default=0, ge=0, le=127)
    #: N m per unit the sensor reports (negative for a sensor mounted the other way).
    torque_sensor_scale_nm: float = Field(default=1.0, ge=-1000.0, le=1000.0, allow_inf_nan=False)
    #: Where the CAN bus log of each run goes (controller/device/bus_log.py); unset = no log.
    bus_log_dir: Path | None = None
    bus_log_format: str = Field(default="blf", pattern="^(blf|asc)$")

    @field_validator("torque_limit_nm")
    @classmethod
    def _torque_within_device(cls, value: float) -> float:
        if value > DEVICE_TORQUE_LIMIT_NM:
            raise ValueError(
                f"torque_limit_nm={value} exceeds the device limit of {DEVICE_TORQUE_LIMIT_NM} N m"
            )
        return value

    @field_validator("knee_speed_limit_rad_per_s")
    @classmethod
    def _speed_within_device(cls, value: float) -> float:
        if value > DEVICE_KNEE_SPEED_LIMIT_RAD_PER_S:
            raise ValueError(
                f"knee_speed_limit_rad_per_s={value} exceeds the gear's "
                f"{DEVICE_KNEE_SPEED_LIMIT_RAD_PER_S} rad/s"
            )
        return value

    @model_validator(mode="after")
    def _range_inside_device(self) -> ControllerSettings:
        if not DEVICE_KNEE_MIN_RAD <= self.knee_min_rad < self.knee_max_rad <= DEVICE_KNEE_MAX_RAD:
            raise ValueError(
                f"knee range [{self.knee_min_rad}, {self.knee_max_rad}] rad must lie inside the device "
                f"range [{DEVICE_KNEE_MIN_RAD}, {DEVICE_KNEE_MAX_RAD}] rad"
            )
        return self


class SimulatorSettings(_GenuSettings):
    """The simulated EPOS process (`genu sim`)."""

    model_config = SettingsConfigDict(env_prefix="GENU_SIM_", extra="forbid", frozen=True)

    host: str = "127.0.0.1"
    port: int = Field(default=54701, ge=1024, le=65535)
    channel: str = "genu-sim"
    node_id: int = Field(default=1, ge=1, le=127)
    spring: int = Field(default=3, ge=1, le=3)
    physics_rate_hz: float = Field(default=2000.0, ge=1000.0, le=20000.0)
    #: Node id of the simulated reference torque sensor (ground-truth spring torque); 0 = none.
    torque_sensor_node_id: int = Field(default=0, ge=0, le=127)
    #: Trainee actions (patient behaviour, fault injection); empty means tcp://host:(port + 1).
    control_endpoint: str = ""

    def resolved_control_endpoint(self) -> str:
        return self.control_endpoint or f"tcp://{self.host}:{self.port + 1}"

    @field_validator("host")
    @classmethod
    def _loopback_only(cls, value: str) -> str:
        # The simulator is a training and test device: it never listens beyond this machine.
        if not (value.startswith("127.") or value in {"localhost", "::1"}):
            raise ValueError(f"host={value!r}: the simulated EPOS listens on loopback only")
        return value


T = TypeVar("T", bound=BaseSettings)


def load(cls: type[T], **overrides: Any) -> T:
    """Build settings or raise ConfigurationError with every refused field spelled out."""
    try:
        return cls(**overrides)
    except ValidationError as exc:
        lines = []
        for err in exc.errors():
            where = ".".join(str(p) for p in err["loc"]) or cls.__name__
            lines.append(f"{where}: {err['msg']}")
        raise ConfigurationError(f"{cls.__name__} refused: " + "; ".join(lines)) from exc
