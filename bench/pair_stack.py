"""`genu sim` and `genu controller` as processes, wired as `genu demo` wires them but without the
backend, and a console's heartbeat over the controller's link: what the benchmarks that play the
console themselves run on."""

from __future__ import annotations

import os
import subprocess
import threading
import time
from pathlib import Path

from controller.link.client import LinkClient
from controller.link.endpoints import LinkEndpoints
from controller.link.messages import CommandKind
from controller.modes import PatientBehaviour
from controller.processes import free_ports, genu_argv, simulated_stack_env, start_sim, stop_in_reverse

#: The controller's first answer on a loaded machine (its imports, the H-infinity design checks).
CONTROLLER_START_TIMEOUT_S = 60.0


class ControllerPair:
    """`genu sim` and `genu controller` only, the spring calibration of CEP 2015 Table 2 stored
    beforehand (the simulated spring); the simulated patient starts as `behaviour`, and
    `sim_control` is the endpoint that changes it (controller.device.sim_control)."""

    def __init__(
        self, workdir: Path, extra_env: dict[str, str], behaviour: PatientBehaviour = PatientBehaviour.WALKER
    ) -> None:
        from controller.control.sensing import SpringCalibration
        from controller.identify.calibration_store import save_calibration

        calibration = workdir / "calibration"
        save_calibration(SpringCalibration.published(3), calibration, 3, source="CEP 2015 Table 2")
        sim_port, control_port, *link = free_ports(5)
        self.endpoints = LinkEndpoints(*(f"tcp://127.0.0.1:{p}" for p in link))
        self.sim_control = f"tcp://127.0.0.1:{control_port}"
        env = {
            **os.environ,
            **simulated_stack_env(sim_port=sim_port, endpoints=self.endpoints, calibration_dir=calibration),
            **extra_env,
        }
        self._log = (workdir / "controller.log").open("wb")
        self.procs: list[subprocess.Popen[bytes]] = []
        try:
            sim = start_sim(
                log_path=workdir / "sim.log", port=sim_port, control_port=control_port,
                args=("--behaviour", behaviour.value), env=env,
            )  # fmt: skip
            self.procs.append(sim.proc)
            self.procs.append(
                subprocess.Popen(genu_argv("controller"), env=env, stdout=self._log, stderr=subprocess.STDOUT)
            )
            client = LinkClient(self.endpoints)
            try:
                deadline = time.monotonic() + CONTROLLER_START_TIMEOUT_S
                while not client.request(CommandKind.STATUS, None, timeout_s=0.5).ok:
                    if time.monotonic() > deadline or self.procs[1].poll() is not None:
                        raise RuntimeError(f"the controller did not answer; logs in {workdir}")
            finally:
                client.close()
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        stop_in_reverse(self.procs)
        self._log.close()


class HeartbeatConsole:
    """Heartbeats every 200 ms on a link client of its own, as the console's."""

    def __init__(self, endpoints: LinkEndpoints) -> None:
        self._stop = threading.Event()
        self._client = LinkClient(endpoints)
        self._thread = threading.Thread(target=self._run, name="bench-console", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.2):
            self._client.request(CommandKind.HEARTBEAT, None, timeout_s=0.5)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._client.close()
