"""What the loop benchmarks run the tick on: `genu sim` with a held leg, the controller as
`genu controller` builds it (controller/app.py's own functions), and a console heartbeat in a
process of its own."""

from __future__ import annotations

import signal
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from controller.app import LoadedCalibration, build_runtime, connect_and_boot
from controller.control.sensing import SpringCalibration
from controller.device.drive_io import DriveFeedback
from controller.device.epos_master import EposMaster
from controller.link.server import LinkServer
from controller.modes import PatientBehaviour
from controller.processes import free_ports, running_sim
from controller.runtime import ControllerRuntime
from controller.safety.drive_protection import drive_configuration
from controller.safety.limits import SafetyLimits
from controller.settings import CanSettings, ControllerSettings, load

#: Generous: on a loaded machine the simulator's imports alone have taken over 30 s.
SIM_START_TIMEOUT_S = 120.0


class _CountingMaster(EposMaster):
    """The controller's EposMaster, noting whether each tick's feedback was fresh (one flag per read)."""

    last_fresh = False

    def read_feedback(self) -> DriveFeedback:
        feedback = super().read_feedback()
        self.last_fresh = feedback.fresh
        return feedback


@contextmanager
def simulated_epos(log_path: Path) -> Iterator[str]:
    """`genu sim` with a held leg on free loopback ports; yields its python-can-remote channel."""
    args = ("--behaviour", PatientBehaviour.HELD.value)
    with running_sim(log_path=log_path, args=args, timeout_s=SIM_START_TIMEOUT_S) as sim:
        yield sim.channel


@dataclass
class _Controller:
    settings: ControllerSettings
    master: _CountingMaster
    link: LinkServer
    runtime: ControllerRuntime


@contextmanager
def controller(channel: str, rate_hz: float, calibration_dir: Path) -> Iterator[_Controller]:
    """What `genu controller` builds (controller/app.py), on `channel`, at `rate_hz`."""
    command, telemetry, estop = (f"tcp://127.0.0.1:{p}" for p in free_ports(3))
    settings = load(
        ControllerSettings, loop_rate_hz=rate_hz, calibration_dir=calibration_dir,
        link_command_endpoint=command, link_telemetry_endpoint=telemetry, link_estop_endpoint=estop,
    )  # fmt: skip
    can_settings = load(CanSettings, interface="remote", channel=channel)
    limits = SafetyLimits.from_settings(settings)
    master = _CountingMaster(can_settings, drive_configuration(settings, limits))
    try:
        connect_and_boot(master, 30, 0.5)
        link = LinkServer.from_settings(settings)
        try:
            published = SpringCalibration.published(settings.spring)
            calibration = LoadedCalibration(published, "published stiffness (CEP 2015 Table 2), bench only")
            runtime = build_runtime(settings, master, link, calibration)
            link.on_estop = runtime.emergency_stop
            try:
                yield _Controller(settings, master, link, runtime)
            finally:
                runtime.shutdown()
        finally:
            link.close()
    finally:
        master.close()


class _Console:
    """bench/console_heartbeat.py in a process of its own, as the clinician's console is."""

    def __init__(self, settings: ControllerSettings, log_path: Path) -> None:
        endpoints = (
            settings.link_command_endpoint,
            settings.link_telemetry_endpoint,
            settings.link_estop_endpoint,
        )
        self.log_path = log_path
        with log_path.open("wb") as out:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "bench.console_heartbeat", *endpoints],
                stdout=out, stderr=subprocess.STDOUT, cwd=Path(__file__).resolve().parents[1],
            )  # fmt: skip

    def stop(self) -> int:
        """Stop the console; how many ENABLE commands it had accepted."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return sum(1 for line in self.log_path.read_text().splitlines() if line.startswith("enabled "))
