"""Where the link's three sockets live."""

from __future__ import annotations

from dataclasses import dataclass, fields

from controller.contract.errors import ConfigurationError
from controller.settings import ControllerSettings

#: Transports the link uses: tcp (loopback or between containers), ipc (Unix sockets), inproc (tests).
SCHEMES = ("tcp://", "ipc://", "inproc://")
#: Setting that names each endpoint, for error messages.
SETTING_OF = {
    "command": "link_command_endpoint",
    "telemetry": "link_telemetry_endpoint",
    "estop": "link_estop_endpoint",
}


@dataclass(frozen=True, slots=True)
class LinkEndpoints:
    """ZeroMQ endpoints (tcp://127.0.0.1:PORT or ipc://PATH). A port of `*` binds a free port."""

    command: str
    telemetry: str
    estop: str

    def __post_init__(self) -> None:
        seen: dict[str, str] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            setting = SETTING_OF[f.name]
            if not isinstance(value, str) or not value.startswith(SCHEMES) or len(value) > 255:
                raise ConfigurationError(
                    f"{setting}={value!r}: must be a ZeroMQ endpoint starting with {', '.join(SCHEMES)}"
                )
            if value in seen and not value.endswith(":*"):
                raise ConfigurationError(f"{setting}={value!r}: already used by {SETTING_OF[seen[value]]}")
            seen[value] = f.name

    @classmethod
    def from_settings(cls, settings: ControllerSettings) -> LinkEndpoints:
        return cls(
            command=settings.link_command_endpoint,
            telemetry=settings.link_telemetry_endpoint,
            estop=settings.link_estop_endpoint,
        )

    @classmethod
    def loopback_any(cls) -> LinkEndpoints:
        """Three free tcp ports on 127.0.0.1 (tests, several controllers on one machine)."""
        return cls("tcp://127.0.0.1:*", "tcp://127.0.0.1:*", "tcp://127.0.0.1:*")
