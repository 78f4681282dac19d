"""Settings of the backend process (environment GENU_*, optional TOML file named by GENU_CONFIG)."""

from __future__ import annotations

import ipaddress
from pathlib import Path

from pydantic import Field, field_validator

from controller.settings import _GenuSettings

_REPO_ROOT = Path(__file__).resolve().parent.parent
_LOOPBACK_ENDPOINTS = ("tcp://127.", "tcp://localhost:", "ipc://", "inproc://")


class BackendSettings(_GenuSettings):
    """The backend: API, console, recorder. It listens on loopback unless told otherwise."""

    db_path: Path = Path("var/genu.sqlite")
    #: Folder of the audit anchor and its key (backend/audit_anchor.py); empty: beside the database.
    audit_anchor_dir: Path | None = None
    host: str = "127.0.0.1"
    port: int = Field(default=8000, ge=1, le=65535)
    frontend_dist: Path = _REPO_ROOT / "frontend" / "dist"
    migrations_dir: Path = _REPO_ROOT / "migrations"
    session_idle_timeout_s: float = Field(default=900.0, gt=0.0, le=86_400.0)
    #: A login ends this long after sign-in however active it is (one clinic shift).
    session_max_lifetime_s: float = Field(default=43_200.0, gt=0.0, le=604_800.0)
    #: Failed logins per account and address (4x per address) before each further one waits a
    #: delay that doubles, up to `login_max_delay_s` (backend/throttle.py): slowed, never locked out.
    login_free_failures: int = Field(default=3, ge=1, le=100)
    login_max_delay_s: float = Field(default=60.0, gt=0.0, le=3600.0)
    #: Addresses (or networks, CIDR) of reverse proxies whose X-Forwarded-For / -Proto are believed;
    #: comma-separated (GENU_TRUSTED_PROXIES). Empty: the socket's peer is the client, always.
    trusted_proxies: str = ""
    controller_command_endpoint: str = "tcp://127.0.0.1:5560"
    controller_telemetry_endpoint: str = "tcp://127.0.0.1:5561"
    controller_estop_endpoint: str = "tcp://127.0.0.1:5562"
    controller_timeout_s: float = Field(default=1.0, gt=0.0, le=10.0)
    #: Most telemetry messages per second to each live console (samples are pushed as they arrive,
    #: coalesced; at 200 Hz they arrive about 100 times a second). At least 50 for smooth plots.
    live_rate_hz: float = Field(default=200.0, ge=50.0, le=500.0)
    #: Loopback port of the 3D knee view that `genu serve` runs (viser); 0: no 3D view. Browsers reach
    #: it through the backend only (/viser/live/, backend/viser_proxy.py).
    viser_port: int = Field(default=8010, ge=0, le=65535)
    #: Control endpoint of a running `genu sim` (trainee behaviours and faults); empty: no simulator.
    sim_control_endpoint: str = ""
    #: Served over TLS by a reverse proxy in front: Secure cookies and HSTS (both on by themselves
    #: when `genu serve` has the certificate).
    cookie_secure: bool = False
    #: TLS of `genu serve` (PEM files); both or neither. Serving beyond loopback needs them, or a
    #: TLS proxy in front named in `trusted_proxies` (see docs/security.md).
    #: Largest request body accepted (413 beyond): the biggest request, a 16-phase schedule, is ~4 kB.
    max_request_body_bytes: int = Field(default=262_144, ge=1024, le=16 * 1024 * 1024)
    #: Serve the interactive API pages (/docs, /redoc). They load their scripts from the internet,
    #: which the console's Content-Security-Policy would refuse, so they are off unless asked for.
    api_docs: bool = False
    tls_cert_path: Path | None = None
    tls_key_path: Path | None = None

    @property
    def tls_enabled(self) -> bool:
        return self.tls_cert_path is not None and self.tls_key_path is not None

    @field_validator("host")
    @classmethod
    def _loopback_default(cls, value: str) -> str:
        if not value:
            raise ValueError("host must not be empty")
        return value

    @field_validator("trusted_proxies")
    @classmethod
    def _proxy_networks(cls, value: str) -> str:
        for entry in trusted_proxy_list(value):
            try:
                ipaddress.ip_network(entry, strict=False)
            except ValueError as exc:
                raise ValueError(
                    f"trusted_proxies: {entry!r} is not an IP address or network (name each proxy;"
                    " '*' would let any client choose its own address)"
                ) from exc
        return value

    @field_validator("sim_control_endpoint")
    @classmethod
    def _sim_on_loopback(cls, value: str) -> str:
        if value and not value.startswith(_LOOPBACK_ENDPOINTS):
            raise ValueError(f"sim_control_endpoint={value!r}: the simulator listens on loopback only")
        return value


def trusted_proxy_list(value: str) -> list[str]:
    """The entries of GENU_TRUSTED_PROXIES."""
    return [entry.strip() for entry in value.split(",") if entry.strip()]
