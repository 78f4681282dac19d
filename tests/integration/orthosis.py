"""A running orthosis for integration tests: `genu sim` and `genu controller` as real processes.

The controller reaches the simulated EPOS over python-can-remote on loopback, exactly as the demo
does; the test talks to the controller over its link (LinkClient, TelemetrySubscriber) and to the
simulator over its trainee control endpoint (SimControlClient).
"""

from __future__ import annotations

import math
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from controller.device.sim_control import SimControlClient
from controller.link.client import LinkClient
from controller.link.endpoints import LinkEndpoints
from controller.link.messages import CommandKind, Reply, TelemetrySample
from controller.link.subscriber import TelemetrySubscriber
from controller.modes import DriveKind, PatientBehaviour
from controller.processes import free_ports, genu_argv, simulated_stack_env, start_sim, stop_in_reverse
from controller.settings import DriveSettings, load

#: The drive GENU_DRIVE names (the EPOS 24/5 unless set), then every other one (see conftest.py).
DEFAULT_DRIVE = load(DriveSettings).drive
EVERY_DRIVE = (DEFAULT_DRIVE, *(kind for kind in DriveKind if kind is not DEFAULT_DRIVE))


@dataclass
class Orthosis:
    link: LinkClient
    telemetry: TelemetrySubscriber
    sim: SimControlClient
    sim_proc: subprocess.Popen[bytes]
    controller_proc: subprocess.Popen[bytes]
    endpoints: LinkEndpoints
    log_dir: Path
    samples: list[TelemetrySample] = field(default_factory=list)
    _heartbeat_stop: threading.Event = field(default_factory=threading.Event)
    can_channel: str = ""  # the simulator's python-can-remote channel, for a CAN monitor
    env: dict[str, str] = field(default_factory=dict)  # the environment both processes run with

    def kill_controller(self) -> float:
        """SIGKILL the controller (no orderly exit); returns time.time() just before the signal."""
        t_s = time.time()
        self.controller_proc.send_signal(signal.SIGKILL)
        self.controller_proc.wait()
        return t_s

    def warm_controller(self) -> subprocess.Popen[bytes]:
        """A controller process with its modules imported, waiting for `start_controller(warm)`."""
        log = (self.log_dir / "controller.log").open("ab")
        proc = subprocess.Popen(
            [sys.executable, "-m", "tests.integration.warm_controller"],
            env={**self.env, "PYTHONPATH": str(Path(__file__).resolve().parents[2])},
            stdin=subprocess.PIPE, stdout=log, stderr=subprocess.STDOUT,
        )  # fmt: skip
        log.close()  # the child holds its own descriptor
        return proc

    def start_controller(self, warm: subprocess.Popen[bytes] | None = None, timeout_s: float = 120.0) -> None:
        """Start a new `genu controller` (after a kill), or let a warm one run, and wait for STATUS."""
        proc = warm if warm is not None else self.warm_controller()
        assert proc.stdin is not None
        proc.stdin.write(b"go\n")
        proc.stdin.close()
        self.controller_proc = proc
        deadline = time.monotonic() + timeout_s
        while not self.link.request(CommandKind.STATUS, None, timeout_s=0.5).ok:
            assert self.controller_proc.poll() is None, (self.log_dir / "controller.log").read_text()
            assert time.monotonic() < deadline, "controller did not answer"
        # What the killed controller published is still queued here and no news of this one (a wait
        # for "enabled, torque reached" would take its last samples): drop it. Bounded, as the new
        # controller keeps publishing; everything queued before its STATUS reply is gone in one pass.
        for _ in range(1000):
            if not self.telemetry.receive(0.0):
                break
        open_session(self.link)

    def command(self, kind: CommandKind, args: dict[str, object] | None = None) -> Reply:
        reply = self.link.request(kind, dict(args) if args else None, timeout_s=2.0)
        return reply

    def ok(self, kind: CommandKind, args: dict[str, object] | None = None) -> Reply:
        reply = self.command(kind, args)
        assert reply.ok, f"{kind.value} refused: {reply.reason}"
        return reply

    def collect(self, seconds: float) -> list[TelemetrySample]:
        """Every sample published during the next `seconds` (gaps filled from the ring buffer)."""
        out: list[TelemetrySample] = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            out += self.telemetry.receive(0.05)
        out += self.telemetry.fill_gaps(self.link)
        out.sort(key=lambda s: s.seq)
        self.samples += out
        return out

    def wait_for(self, predicate: object, timeout_s: float) -> TelemetrySample:
        assert callable(predicate)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for sample in self.telemetry.receive(0.05):
                if predicate(sample):
                    return sample
        raise AssertionError(f"no sample satisfied the condition within {timeout_s} s")

    def start_console_heartbeat(self) -> None:
        """Stand in for the clinician's console: heartbeats every 200 ms on a client of its own."""
        self._heartbeat_stop.clear()

        def run() -> None:
            client = LinkClient(self.endpoints)
            try:
                while not self._heartbeat_stop.wait(0.2):
                    client.request(CommandKind.HEARTBEAT, None, timeout_s=0.5)
            finally:
                client.close()

        threading.Thread(target=run, name="console-heartbeat", daemon=True).start()

    def stop_console_heartbeat(self) -> None:
        self._heartbeat_stop.set()


def rms(values: list[float]) -> float:
    return math.sqrt(sum(v * v for v in values) / len(values)) if values else math.nan


#: The session these tests open on the controller, standing in for the backend's.
TEST_SESSION = {"session": "integration-test", "account": "tests"}


def open_session(link: LinkClient) -> None:
    """Open the session motion commands need (controller/session_gate.py), as the backend does."""
    reply = link.request(CommandKind.OPEN_SESSION, TEST_SESSION, timeout_s=2.0)
    assert reply.ok, reply.reason


#: The calibration file `calibrate` made first in this test run, per spring number.
_CALIBRATED: dict[int, Path] = {}


def calibrate(directory: Path, spring: int = 3) -> Path:
    """Run the spring calibration procedure on the lockstep twin (as the demo does). The twin is
    deterministic: the procedure runs once per test run and later directories get a copy of its file."""
    target = directory / f"spring-{spring}.json"
    if target.exists():
        return directory
    if spring in _CALIBRATED:
        directory.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(_CALIBRATED[spring], target)
        return directory
    subprocess.run(
        genu_argv(
            "characterize", "--quiet", "--spring", str(spring), "spring",
            "--calibration-dir", str(directory), "--dwell-s", "0.3",
        ),
        check=True, capture_output=True,
    )  # fmt: skip
    _CALIBRATED[spring] = target
    return directory


@contextmanager
def running_orthosis(
    tmp: Path,
    calibration_dir: Path,
    *,
    rate_hz: float = 200.0,
    behaviour: PatientBehaviour = PatientBehaviour.HELD,
    extra_env: dict[str, str] | None = None,
    drive: DriveKind | None = None,
    sim_args: tuple[str, ...] = (),
) -> Iterator[Orthosis]:
    """`genu sim` and `genu controller` on `drive` (None: whatever GENU_DRIVE names)."""
    sim_port, control_port, *link_ports = free_ports(5)
    control = f"tcp://127.0.0.1:{control_port}"
    endpoints = LinkEndpoints(*(f"tcp://127.0.0.1:{p}" for p in link_ports))
    env = {
        **os.environ,
        **simulated_stack_env(
            sim_port=sim_port, endpoints=endpoints, calibration_dir=calibration_dir, sim_control=control
        ),
        "GENU_LOOP_RATE_HZ": str(rate_hz),
        **(extra_env or {}),
        **({"GENU_DRIVE": drive.value} if drive is not None else {}),
    }
    tmp.mkdir(parents=True, exist_ok=True)
    sim_proc = start_sim(
        log_path=tmp / "sim.log", port=sim_port, control_port=control_port,
        args=("--behaviour", behaviour.value, *sim_args), env=env, timeout_s=120.0,
    ).proc  # fmt: skip
    ctl_log = (tmp / "controller.log").open("wb")
    controller_proc: subprocess.Popen[bytes] | None = None
    link: LinkClient | None = None
    telemetry: TelemetrySubscriber | None = None
    orthosis_ref: list[Orthosis] = []
    try:
        deadline = time.monotonic() + 120  # imports alone take tens of seconds on a loaded machine
        controller_proc = subprocess.Popen(
            genu_argv("controller"), env=env, stdout=ctl_log, stderr=subprocess.STDOUT
        )
        link = LinkClient(endpoints)
        telemetry = TelemetrySubscriber(endpoints.telemetry)
        while True:
            assert controller_proc.poll() is None, (tmp / "controller.log").read_text()
            assert time.monotonic() < deadline, "controller did not answer"
            if link.request(CommandKind.STATUS, None, timeout_s=0.5).ok:
                break
        if drive is not None:  # the controller names the profile it configured the drive with
            assert f"drive ({drive.value}) configured" in (tmp / "controller.log").read_text()
        open_session(link)
        orthosis = Orthosis(
            link, telemetry, SimControlClient(control), sim_proc, controller_proc, endpoints, tmp,
            can_channel=env["GENU_CAN_CHANNEL"], env=env,
        )  # fmt: skip
        orthosis_ref.append(orthosis)
        yield orthosis
        orthosis.stop_console_heartbeat()
    finally:
        for client in (telemetry, link):
            if client is not None:
                client.close()
        if controller_proc is not None and orthosis_ref:
            controller_proc = orthosis_ref[0].controller_proc  # the newest, after restarts
        stop_in_reverse([sim_proc, controller_proc])  # the controller first
        ctl_log.close()
