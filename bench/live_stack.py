"""The whole system the live bench watches, on loopback ports: the simulated EPOS, the controller
and the backend with its 3D view, a clinician's session on it, and two listeners beside the
browser (the controller's telemetry and a viser client of the 3D view)."""

from __future__ import annotations

import asyncio
import math
import os
import re
import subprocess
import threading
import time
from pathlib import Path

import httpx

from controller.link.endpoints import LinkEndpoints
from controller.link.subscriber import TelemetrySubscriber
from controller.processes import (
    free_ports,
    genu_argv,
    port_open,
    simulated_stack_env,
    start_sim,
    stop_in_reverse,
)

_READOUT_SEQ = re.compile(r'data-seq="(\d+)"')
_READOUT_APPLIED = re.compile(r'data-applied-unix-s="([0-9.]+)"')


class _ViewWire:
    """A viser client of the 3D view that renders nothing: the poses the server sends, as they
    arrive (seq, host time the server applied it, host time it arrived)."""

    def __init__(self, port: int) -> None:
        self.poses: list[tuple[int, float, float]] = []
        self.error = ""
        self._url = f"ws://127.0.0.1:{port}/"
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bench-live-viser", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            asyncio.run(self._receive())
        except Exception as exc:  # reported with the figures, not raised from a thread
            self.error = f"{type(exc).__name__}: {exc}"

    async def _receive(self) -> None:
        import msgspec
        import viser
        import zstandard
        from websockets.asyncio.client import connect

        decompress = zstandard.ZstdDecompressor()
        last = -1
        async with connect(self._url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None) as ws:  # type: ignore[list-item]
            while not self._stop.is_set():
                try:
                    raw = await asyncio.wait_for(ws.recv(), 0.25)
                except TimeoutError:
                    continue
                t = time.time()
                assert isinstance(raw, bytes)
                size = int.from_bytes(raw[:8], "little")
                compressed = int.from_bytes(raw[8:16], "little")
                window = msgspec.msgpack.decode(decompress.decompress(raw[16 : 16 + compressed], size))
                for message in window["messages"]:
                    if message.get("type") != "GuiUpdateMessage":
                        continue
                    content = message.get("updates", {}).get("content")
                    if not isinstance(content, str):
                        continue
                    seq, applied = _READOUT_SEQ.search(content), _READOUT_APPLIED.search(content)
                    if seq is not None and int(seq.group(1)) != last:
                        last = int(seq.group(1))
                        self.poses.append((last, float(applied.group(1)) if applied else math.nan, t))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=3.0)


class _Stack:
    """Simulated EPOS, controller and backend (`genu serve` with its 3D view) on loopback ports."""

    def __init__(self, workdir: Path, extra_env: dict[str, str] | None = None) -> None:
        calibration = workdir / "calibration"
        subprocess.run(
            genu_argv("characterize", "--quiet", "--spring", "3", "spring",
                      "--calibration-dir", str(calibration), "--dwell-s", "0.3"),
            check=True, capture_output=True,
        )  # fmt: skip
        sim_port, control_port, self.port, self.viser_port, *link = free_ports(7)
        self.endpoints = LinkEndpoints(*(f"tcp://127.0.0.1:{p}" for p in link))
        env = {
            **os.environ,
            **simulated_stack_env(sim_port=sim_port, endpoints=self.endpoints, calibration_dir=calibration),
            **(extra_env or {}),
        }
        self.procs: list[subprocess.Popen[bytes]] = []
        self._logs = [(workdir / f"{name}.log").open("wb") for name in ("controller", "backend")]
        try:
            sim = start_sim(
                log_path=workdir / "sim.log", port=sim_port, control_port=control_port,
                args=("--behaviour", "walker"), env=env,
            )  # fmt: skip
            self.procs.append(sim.proc)
            self.procs.append(
                subprocess.Popen(
                    genu_argv("controller"), env=env, stdout=self._logs[0], stderr=subprocess.STDOUT
                )
            )
            db = workdir / "genu.sqlite"
            self.username, self.password = _clinician_account(db)
            self.procs.append(
                subprocess.Popen(
                    genu_argv(
                        "serve",
                        "--port",
                        str(self.port),
                        "--db",
                        str(db),
                        "--viser-port",
                        str(self.viser_port),
                    ),
                    env=env,
                    stdout=self._logs[1],
                    stderr=subprocess.STDOUT,
                )
            )
            deadline = time.monotonic() + 60.0
            while not (port_open(self.port) and port_open(self.viser_port)):
                if time.monotonic() > deadline or any(p.poll() is not None for p in self.procs):
                    raise RuntimeError(f"the stack did not start; logs in {workdir}")
                time.sleep(0.2)
        except BaseException:
            self.close()
            raise
        self.base_url = f"http://127.0.0.1:{self.port}"

    def close(self) -> None:
        stop_in_reverse(self.procs)  # backend, controller, then the simulated drive
        for log in self._logs:
            log.close()


def _clinician_account(db: Path) -> tuple[str, str]:
    """(username, one-time password) of the demo clinician, as `genu demo` creates it."""
    from backend.context import Role
    from backend.db import Store
    from backend.demo_accounts import DEMO_USERS, create_demo_accounts
    from backend.settings import BackendSettings

    store = Store(db, BackendSettings.model_fields["migrations_dir"].default)
    try:
        passwords = create_demo_accounts(store, time.time())
    finally:
        store.close()
    username = DEMO_USERS[Role.CLINICIAN]
    return username, passwords[username]


def _session(base_url: str, username: str, password: str) -> int:
    with httpx.Client(base_url=base_url, headers={"Origin": base_url}, timeout=20) as c:
        login = c.post("/api/auth/login", json={"username": username, "password": password})
        login.raise_for_status()
        c.headers["X-Genu-CSRF"] = login.json()["csrf_token"]
        patient = c.post(
            "/api/patients",
            json={
                "record_number": "BENCH-LIVE", "first_name": "Bench", "last_name": "Walker",
                "birth_date": "1970-01-01", "sex": "male", "body_mass_kg": 75.0, "height_m": 1.78,
                "treated_side": "left", "knee_min_deg": 0.0, "knee_max_deg": 100.0,
                "torque_limit_nm": 8.0, "is_demo": True,
            },
        )  # fmt: skip
        patient.raise_for_status()
        session = c.post(
            "/api/sessions",
            json={"patient_id": patient.json()["id"], "mode": "transparent", "device": "simulated"},
        )
        session.raise_for_status()
        return int(session.json()["id"])


class _Ticks:
    """The controller's telemetry as the bench receives it: seq -> unix_time_s of its tick."""

    def __init__(self, endpoint: str) -> None:
        self.unix_time_s: dict[int, float] = {}
        #: seq -> host time the sample arrived here (a subscriber like the backend's own)
        self.arrived_unix_s: dict[int, float] = {}
        self._sub = TelemetrySubscriber(endpoint)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bench-live-ticks", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            batch = self._sub.receive(0.05)
            t = time.time()
            for s in batch:
                self.unix_time_s[s.seq] = s.unix_time_s
                self.arrived_unix_s[s.seq] = t

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._sub.close()
