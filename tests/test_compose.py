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


def test_compose_declares_backend_controller_and_sim_profile() -> None:
    services = _config("sim")["services"]
    assert {"backend", "controller", "sim"} <= set(services)
    assert services["controller"]["network_mode"] == "host"
    assert services["sim"].get("profiles") == ["sim"]
    # docker-compose 1.29 lists every service in `config`; only the simulator carries a profile
    others = {name: svc for name, svc in services.items() if name != "sim"}
    assert all(not svc.get("profiles") for svc in others.values()), "only the simulator is in a profile"


def test_compose_commands_are_genu_subcommands() -> None:
    for name, service in _config("sim")["services"].items():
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
    for name, service in _config("sim")["services"].items():
        dockerfile = ROOT / service["build"]["dockerfile"]
        assert dockerfile.is_file(), f"{name}: {dockerfile} is missing"
        assert "pip install" in dockerfile.read_text()


def test_every_service_shares_the_link_keys() -> None:
    """The link admits only clients holding Genu's keys (controller/link/keys.py): the backend, the
    controller and the simulator must see the same key directory."""
    from controller.link.keys import KEYS_DIR_ENV

    services = _config("sim")["services"]
    dirs = {name: svc["environment"][KEYS_DIR_ENV] for name, svc in services.items()}
    assert len(set(dirs.values())) == 1, dirs
    for name, svc in services.items():
        mounts = [v["target"] if isinstance(v, dict) else str(v).split(":")[1] for v in svc["volumes"]]
        assert any(dirs[name].startswith(m + "/") for m in mounts), f"{name}: keys not on a shared volume"
