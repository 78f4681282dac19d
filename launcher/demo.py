"""`genu demo`: the whole system on the simulated orthosis, on this machine only.

Starts the simulated EPOS (`genu sim`), the controller (`genu controller`, over python-can-remote
on loopback) and the backend serving the console (`genu serve`), creates the demo accounts with
fresh one-time passwords, prints the URL and the logins, and stops everything on Ctrl-C.
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from types import FrameType

from controller.link.endpoints import LinkEndpoints
from controller.modes import PatientBehaviour
from controller.processes import (
    ChildSpec,
    ProcessGroup,
    ProcessGroupError,
    free_ports,
    genu_argv,
    simulated_stack_env,
    wait_for_first_exit,
)


class _Interrupted(Exception):
    pass


def _calibrate(calibration_dir: Path, spring: int, log: Path) -> None:
    """The simulated unit's spring calibration, made once like a unit's factory calibration.

    It runs the spring calibration procedure (CEP 2015 sec. 3.1) on the lockstep twin of the
    simulated orthosis, with the same plant parameters as `genu sim`.
    """
    if (calibration_dir / f"spring-{spring}.json").exists():
        return
    print(f"genu demo: calibrating spring {spring} of the simulated orthosis ...", flush=True)
    with log.open("ab") as out:
        subprocess.run(
            genu_argv(
                "characterize", "--quiet", "--spring", str(spring), "spring",
                "--calibration-dir", str(calibration_dir), "--dwell-s", "0.5",
            ),
            check=True, stdout=out, stderr=subprocess.STDOUT,
        )  # fmt: skip


def _demo_accounts(db_path: Path) -> dict[str, tuple[str, str]]:
    """username -> (role, one-time password); created, or reset with a new password, at every start."""
    from backend.db import Store
    from backend.demo_accounts import DEMO_USERS, create_demo_accounts
    from backend.settings import BackendSettings

    store = Store(db_path, BackendSettings.model_fields["migrations_dir"].default)
    try:
        passwords = create_demo_accounts(store, time.time())
    finally:
        store.close()
    roles = {username: role.value for role, username in DEMO_USERS.items()}
    return {username: (roles[username], password) for username, password in passwords.items()}


def _one_time(db_path: Path, usernames: list[str]) -> None:
    """The printed passwords are one-time: each demo user chooses their own at first sign-in."""
    from backend.db import Store
    from backend.demo_accounts import require_password_change
    from backend.settings import BackendSettings

    store = Store(db_path, BackendSettings.model_fields["migrations_dir"].default)
    try:
        require_password_change(store, usernames)
    finally:
        store.close()


DEMO_BEHAVIOUR = PatientBehaviour.WALKER

DEMO_PATIENTS = (
    {
        "record_number": "DEMO-001", "first_name": "Ana", "last_name": "Treadmill",
        "birth_date": "1961-04-12", "sex": "female", "body_mass_kg": 68.0, "height_m": 1.64,
        "treated_side": "right", "diagnosis": "Stroke, right hemiparesis (simulated patient)",
        "notes": "Simulated walker for trainees.", "knee_min_deg": 0.0, "knee_max_deg": 70.0,
        "is_demo": True,
    },
    {
        "record_number": "DEMO-002", "first_name": "Bruno", "last_name": "Resisting",
        "birth_date": "1975-09-30", "sex": "male", "body_mass_kg": 82.0, "height_m": 1.79,
        "treated_side": "left", "diagnosis": "Incomplete spinal cord injury (simulated patient)",
        "notes": "Simulated resisting and spastic behaviours.", "knee_min_deg": 0.0,
        "knee_max_deg": 90.0, "is_demo": True,
    },
)  # fmt: skip


def _demo_patients(base_url: str, username: str, password: str) -> None:
    """Demo patients, created through the API like a clinician would (once per database), with the
    torque limit the controller is configured for, so that a session starts with every default; a
    demo patient kept from an earlier start with more than that is brought down to it."""
    import httpx

    with httpx.Client(base_url=base_url, headers={"Origin": base_url}, timeout=10.0) as client:
        login = client.post("/api/auth/login", json={"username": username, "password": password})
        login.raise_for_status()
        client.headers["X-Genu-CSRF"] = login.json()["csrf_token"]
        limit_nm = client.get("/api/limits").json()["torque_limit_max_nm"]
        existing = {p["record_number"]: p for p in client.get("/api/patients").json()}
        for patient in DEMO_PATIENTS:
            kept = existing.get(str(patient["record_number"]))
            if kept is None:
                client.post("/api/patients", json={**patient, "torque_limit_nm": limit_nm}).raise_for_status()
            elif kept["is_demo"] and kept["torque_limit_nm"] > limit_nm:
                client.patch(
                    f"/api/patients/{kept['id']}", json={"torque_limit_nm": limit_nm}
                ).raise_for_status()
        client.post("/api/auth/logout")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="genu demo", description=__doc__.splitlines()[0])
    parser.add_argument("--port", type=int, default=8000, help="console port on 127.0.0.1")
    parser.add_argument("--data-dir", type=Path, default=Path("var/demo"), help="database, logs, calibration")
    parser.add_argument("--spring", type=int, choices=(1, 2, 3), default=3)
    args = parser.parse_args(list(argv) if argv is not None else None)

    data: Path = args.data_dir.resolve()
    (data / "logs").mkdir(parents=True, exist_ok=True)
    calibration_dir = data / "calibration"
    db_path = data / "genu.sqlite"
    sim_port, control_port, viser_port, *link_ports = free_ports(6, avoid={args.port})
    endpoints = LinkEndpoints(*(f"tcp://127.0.0.1:{port}" for port in link_ports))
    sim_control = f"tcp://127.0.0.1:{control_port}"
    common = {
        # the controller binds the link's endpoints, the backend connects to them
        **simulated_stack_env(
            sim_port=sim_port, endpoints=endpoints, calibration_dir=calibration_dir, sim_control=sim_control
        ),
        "GENU_SPRING": str(args.spring),
        "GENU_SIM_SPRING": str(args.spring),
    }

    _calibrate(calibration_dir, args.spring, data / "logs" / "calibration.log")

    logins = _demo_accounts(db_path)

    def _stop(signum: int, frame: FrameType | None) -> None:
        del frame
        raise _Interrupted(signum)

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    group = ProcessGroup()
    try:
        group.start(
            ChildSpec(
                "simulated EPOS",
                # The demo's simulated patient walks, as on a treadmill (the trainee screen changes it).
                genu_argv("sim", "--port", str(sim_port), "--behaviour", DEMO_BEHAVIOUR.value),
                common,
                ready_port=sim_port,
                log_path=data / "logs" / "sim.log",
            )
        )
        group.start(
            ChildSpec(
                "controller",
                genu_argv("controller"),
                common,
                log_path=data / "logs" / "controller.log",
            )
        )
        group.start(
            ChildSpec(
                "backend",
                genu_argv(
                    "serve", "--port", str(args.port), "--db", str(db_path), "--viser-port", str(viser_port)
                ),
                common,
                ready_port=args.port,
                log_path=data / "logs" / "backend.log",
            ),
            timeout_s=60.0,
        )
        clinician = next(u for u, (role, _) in logins.items() if role == "clinician")
        _demo_patients(f"http://127.0.0.1:{args.port}", clinician, logins[clinician][1])
        _one_time(db_path, list(logins))
        print()
        print(f"Genu is running on the simulated orthosis:  http://127.0.0.1:{args.port}/")
        # The viser server itself has no login: the console embeds it through the backend.
        print("The 3D knee view is on the live session screen (after login).")
        print("One-time logins (new passwords at every start; each asks for a password of your own):")
        for username, (role, password) in logins.items():
            print(f"  {role:<10} user {username:<10} password {password}")
        print(f"Logs in {data / 'logs'}. Press Ctrl-C to stop.", flush=True)
        name, code = wait_for_first_exit(group)
        print(f"genu demo: {name} exited with code {code}; stopping the others", file=sys.stderr)
        return 1
    except _Interrupted:
        print("\ngenu demo: stopping ...", flush=True)
        return 0
    except ProcessGroupError as exc:
        print(f"genu demo: {exc}; see the logs in {data / 'logs'}", file=sys.stderr)
        return 1
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        group.stop()
        print("genu demo: stopped.", flush=True)
