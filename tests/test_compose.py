"""docker-compose.yml is valid and declares what the code runs (no Docker engine here: config only)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest
import yaml

from controller.cli import SUBCOMMANDS

ROOT = Path(__file__).resolve().parents[1]


def _config(*profiles: str) -> dict[str, Any]:
    exe = shutil.which("docker-compose")
    if exe is None:
        pytest.fail("docker-compose is not installed: scripts/setup --test-tools installs it")
    args = [exe, "-f", str(ROOT / "docker-compose.yml")]
    for p in profiles:
        args += ["--profile", p]
    out = subprocess.run([*args, "config"], capture_output=True, text=True, cwd=ROOT, check=False)
    assert out.returncode == 0, out.stderr
    loaded: dict[str, Any] = yaml.safe_load(out.stdout)
    return loaded


def _genu_services(*profiles: str) -> dict[str, Any]:
    """The services built from this repository (the reverse proxy is Caddy's image)."""
    return {name: svc for name, svc in _config(*profiles)["services"].items() if "build" in svc}


def test_compose_declares_backend_controller_and_sim_profile() -> None:
    services = _config("sim")["services"]
    assert {"backend", "controller", "sim", "proxy"} <= set(services)
    assert services["controller"]["network_mode"] == "host"
    assert services["sim"].get("profiles") == ["sim"]
    # docker-compose 1.29 lists every service in `config`; only the simulator carries a profile
    others = {name: svc for name, svc in services.items() if name != "sim"}
    assert all(not svc.get("profiles") for svc in others.values()), "only the simulator is in a profile"


def test_compose_commands_are_genu_subcommands() -> None:
    for name, service in _genu_services("sim").items():
        command = service["command"]
        assert command[0] == "genu", f"{name} does not run genu"
        assert command[1] in SUBCOMMANDS, f"{name} runs unknown subcommand {command[1]}"


def test_compose_ports_match_the_settings_defaults() -> None:
    from backend.settings import BackendSettings
    from controller.settings import SimulatorSettings

    services = _config("sim")["services"]

    def flag(service: str, name: str) -> str:
        cmd = services[service]["command"]
        return str(cmd[cmd.index(name) + 1])

    assert int(flag("backend", "--port")) == BackendSettings.model_fields["port"].default
    assert int(flag("sim", "--port")) == SimulatorSettings.model_fields["port"].default


def test_dockerfiles_exist_for_every_build() -> None:
    for name, service in _genu_services("sim").items():
        dockerfile = ROOT / service["build"]["dockerfile"]
        assert dockerfile.is_file(), f"{name}: {dockerfile} is missing"
        assert "pip install" in dockerfile.read_text()


def test_every_service_shares_the_link_keys() -> None:
    """The link admits only clients holding Genu's keys (controller/link/keys.py): the backend, the
    controller and the simulator must see the same key directory."""
    from controller.link.keys import KEYS_DIR_ENV

    services = _genu_services("sim")
    dirs = {name: svc["environment"][KEYS_DIR_ENV] for name, svc in services.items()}
    assert len(set(dirs.values())) == 1, dirs
    for name, svc in services.items():
        mounts = [v["target"] if isinstance(v, dict) else str(v).split(":")[1] for v in svc["volumes"]]
        assert any(dirs[name].startswith(m + "/") for m in mounts), f"{name}: keys not on a shared volume"


def _caddy_directives() -> list[list[str]]:
    """The Caddyfile's lines as words, comments dropped."""
    text = (ROOT / "docker" / "Caddyfile").read_text()
    return [line.split("#")[0].split() for line in text.splitlines() if line.split("#")[0].strip()]


def test_the_clinic_network_reaches_the_backend_only_through_the_tls_proxy() -> None:
    """Caddy in front (HTTPS with the clinic's certificate, every path forwarded, the 3D views'
    /viser/... and the live WebSocket among them), the backend on loopback and not published, and
    the backend told to believe the proxy's forwarded headers and to mark its cookie Secure."""
    from backend.settings import BackendSettings
    from backend.tls import is_loopback

    services = _config()["services"]
    backend, proxy = services["backend"], services["proxy"]
    command = backend["command"]
    assert is_loopback(command[command.index("--host") + 1]), "the backend must listen on loopback only"
    assert "ports" not in backend and "ports" not in proxy  # host network: nothing else is published
    assert backend["environment"]["GENU_TRUSTED_PROXIES"] == "127.0.0.1"
    assert BackendSettings(cookie_secure=backend["environment"]["GENU_COOKIE_SECURE"]).cookie_secure
    assert proxy["image"].startswith("caddy:2.") and proxy["network_mode"] == "host"
    # docker-compose 1.29 writes each mount as "source:target:mode".
    mounts = {target: (source, mode) for source, target, mode in (v.split(":") for v in proxy["volumes"])}
    assert mounts["/etc/caddy/Caddyfile"] == (str(ROOT / "docker" / "Caddyfile"), "ro")
    assert mounts["/etc/genu-tls"] == (str(ROOT / "docker" / "tls"), "ro")

    directives = _caddy_directives()
    backend_port = command[command.index("--port") + 1]
    proxied = [d for d in directives if d[0] == "reverse_proxy"]
    # One upstream, for every path (no matcher): the console, /api, /api/live and /viser/...
    assert proxied == [["reverse_proxy", f"127.0.0.1:{backend_port}"]]
    assert ["tls", "/etc/genu-tls/cert.pem", "/etc/genu-tls/key.pem"] in directives
    site = next(d for d in directives if d[-1] == "{" and d[0].startswith("{$GENU_SITE_ADDRESS"))
    assert site[0].endswith(":443"), "HTTPS only on the clinic network"
    assert ["header", "-Server"] in directives and ["admin", "off"] in directives
