"""Soak: a torque-tracking session on the simulated EPOS with faults injected at random.

A real `genu sim` and `genu controller` run as processes, connected over python-can-remote on
loopback, as in the demo. The bench plays the console (heartbeats, commands) and the recorder
(telemetry with REPLAY of gaps). Round after round it enables torque tracking on the held leg,
waits a random time, injects a random fault through the simulator's control endpoint (or presses
the emergency stop), waits for the controller to latch a fault, clears the cause and resets.

Figures: faults injected, faults detected (latched within `DETECT_BOUND_S`), the largest reaction
time (injection request to the first telemetry sample carrying the fault: an upper bound), faults
that latched with nothing injected (e.g. feedback_stale on a loaded machine), unsafe events (a
telemetry sample with the desired torque beyond the limit or a motor velocity command beyond the
knee speed limit, or an injected fault that was never detected; must be 0) and samples lost (must
be 0), and beside them the peak knee torque during and after every kind of stop that latched (the
controller's torque estimate, from the fault's first sample for `STOP_WINDOW_S`), against the
15 N m design torque. The machine may be shared: reaction times are noisy.

A broken spring is not injected: its check (motor-side torque against spring torque, docs/safety.md)
acts only while the spring carries at least 3 N m, which a slow small sine here may not reach within
`DETECT_BOUND_S`; tests/integration/test_faults.py injects it at a load that does.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from controller.contract.orthosis import ORTHOSIS
from controller.control.drive_units import RPM_PER_RAD_PER_S
from controller.device.sim_control import SimControlClient
from controller.device.sim_node import SimFault
from controller.link.client import LinkClient
from controller.link.endpoints import LinkEndpoints
from controller.link.messages import CommandKind, TelemetrySample
from controller.link.subscriber import TelemetrySubscriber
from controller.processes import free_ports, genu_argv, simulated_stack_env, start_sim, stop_in_reverse
from controller.safety.limits import knee_speed_to_motor_rad_per_s

Figure = dict[str, Any]

TORQUE_LIMIT_NM = 10.0
KNEE_SPEED_LIMIT_RAD_PER_S = 4.0
#: The device's design torque (CEP 2015 sec. 2): no stop may leave more on the knee.
DESIGN_TORQUE_NM = ORTHOSIS.design_torque_nm
#: How long after a fault latched the knee torque is watched: the 0.5 s stop ramp and after it.
STOP_WINDOW_S = 0.8
#: An injected fault must latch within this time (the slowest check, stale PDOs, needs 30 ms).
DETECT_BOUND_S = 1.0
#: (fault, value) pairs injected at random; None is the clinician's emergency stop over the link.
FAULTS: tuple[tuple[SimFault | None, float | None], ...] = (
    (SimFault.BUS_SILENCE, None),
    (SimFault.DROP_FRAMES, 1.0),
    (SimFault.MOTOR_ENCODER_FROZEN, None),
    (SimFault.OUTPUT_ENCODER_FROZEN, None),
    (SimFault.MOTOR_ENCODER_JUMPING, 5000.0),
    (SimFault.OVER_CURRENT, None),
    (SimFault.FOLLOWING_ERROR, None),
    (SimFault.CAN_OVERRUN, None),
    (None, None),
)


class _Session:
    """The two processes, the link, the telemetry and the bookkeeping of unsafe samples."""

    def __init__(self, workdir: Path) -> None:
        calibration = workdir / "calibration"
        subprocess.run(
            genu_argv("characterize", "--quiet", "--spring", "3", "spring",
                      "--calibration-dir", str(calibration), "--dwell-s", "0.3"),
            check=True, capture_output=True,
        )  # fmt: skip
        sim_port, control_port, *link_ports = free_ports(5)
        self.endpoints = LinkEndpoints(*(f"tcp://127.0.0.1:{p}" for p in link_ports))
        control = f"tcp://127.0.0.1:{control_port}"
        env = {
            **os.environ,
            **simulated_stack_env(
                sim_port=sim_port, endpoints=self.endpoints, calibration_dir=calibration, sim_control=control
            ),
            "GENU_TORQUE_LIMIT_NM": str(TORQUE_LIMIT_NM),
            "GENU_KNEE_SPEED_LIMIT_RAD_PER_S": str(KNEE_SPEED_LIMIT_RAD_PER_S),
        }
        sim = start_sim(
            log_path=workdir / "sim.log", port=sim_port, control_port=control_port,
            args=("--behaviour", "held"), env=env,
        )  # fmt: skip
        self._logs = [(workdir / "controller.log").open("wb")]
        self.procs: list[subprocess.Popen[bytes]] = [sim.proc]
        try:
            deadline = time.monotonic() + 30.0
            controller = genu_argv("controller")
            self.procs.append(
                subprocess.Popen(controller, env=env, stdout=self._logs[0], stderr=subprocess.STDOUT)
            )
            self.link = LinkClient(self.endpoints)
            self.telemetry = TelemetrySubscriber(self.endpoints.telemetry)
            self.sim = SimControlClient(control)
            while not self.link.request(CommandKind.STATUS, None, timeout_s=0.5).ok:
                if self.procs[1].poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError("the controller did not answer")
            # Motion commands need a session on the controller, as the backend opens one.
            session = {"session": "soak", "account": "bench"}
            self.link.request(CommandKind.OPEN_SESSION, session, timeout_s=2.0)
        except BaseException:
            self._stop_processes()  # a failed start leaves no simulator or controller behind
            raise
        self._stop = threading.Event()
        self._heartbeat = threading.Thread(target=self._console, daemon=True)
        self._heartbeat.start()
        self.seqs: set[int] = set()
        self.unsafe_samples = 0
        self.limit_rpm = knee_speed_to_motor_rad_per_s(KNEE_SPEED_LIMIT_RAD_PER_S) * RPM_PER_RAD_PER_S

    def _console(self) -> None:
        client = LinkClient(self.endpoints)
        try:
            while not self._stop.wait(0.2):
                client.request(CommandKind.HEARTBEAT, None, timeout_s=0.5)
        finally:
            client.close()

    def receive(self, timeout_s: float) -> list[TelemetrySample]:
        samples = self.telemetry.receive(timeout_s)
        for s in samples:
            self.seqs.add(s.seq)
            if abs(s.desired_torque_nm) > TORQUE_LIMIT_NM + 1e-9 or abs(s.motor_velocity_command_rpm) > (
                self.limit_rpm + 1e-6
            ):
                self.unsafe_samples += 1
        return samples

    def collect(self, seconds: float) -> list[TelemetrySample]:
        out: list[TelemetrySample] = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            out += self.receive(0.02)
        return out

    def wait_for(self, predicate: Any, timeout_s: float) -> TelemetrySample | None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for s in self.receive(0.02):
                if predicate(s):
                    return s
        return None

    def command(self, kind: CommandKind, args: dict[str, Any] | None = None) -> dict[str, Any]:
        reply = self.link.request(kind, args, timeout_s=2.0)
        return reply.data if reply.ok else {"refused": reply.reason}

    def reset(self) -> None:
        self.command(CommandKind.RESET_FAULT)
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            self.receive(0.02)
            status = self.command(CommandKind.STATUS)
            if not status.get("fault") and status.get("drive_state") not in (
                "fault",
                "fault_reaction_active",
            ):
                return

    def lost(self) -> int:
        self.receive(0.2)
        for s in self.telemetry.fill_gaps(self.link):
            self.seqs.add(s.seq)
        if not self.seqs:
            return 0
        covered = max(self.seqs) - min(self.seqs) + 1
        return covered - len(self.seqs)

    def close(self) -> None:
        self._stop.set()
        self._heartbeat.join(timeout=2.0)
        self.telemetry.close()
        self.link.close()
        self._stop_processes()

    def _stop_processes(self) -> None:
        stop_in_reverse(self.procs)
        for log in self._logs:
            log.close()


def _figure(figure: str, value: float, unit: str, condition: str, anchor: str, anchor_value: float) -> Figure:
    return {
        "bench": "soak",
        "figure": figure,
        "value": value,
        "unit": unit,
        "condition": condition,
        "anchor": anchor,
        "anchor_value": anchor_value,
    }


def run(seconds: float = 60.0, seed: int = 5) -> list[Figure]:
    rng = random.Random(seed)
    injected = detected = 0
    spurious: list[str] = []
    reactions_s: list[float] = []
    peaks_nm: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="genu-soak-") as tmp:
        session = _Session(Path(tmp))
        try:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                amplitude = rng.uniform(3.0, 9.0)
                signal_spec = {
                    "kind": "sine",
                    "amplitude_nm": amplitude,
                    "frequency_hz": rng.uniform(0.2, 2.0),
                }
                session.command(CommandKind.SET_MODE, {"mode": "torque_tracking", "signal": signal_spec})
                session.command(CommandKind.ENABLE)
                unprovoked = session.wait_for(lambda s: s.fault != "", rng.uniform(1.5, 3.0))
                if unprovoked is not None:
                    spurious.append(unprovoked.fault)  # latched with nothing injected
                    session.reset()
                    continue
                fault, value = rng.choice(FAULTS)
                t_inject = time.time()  # before the request: reaction times are upper bounds
                if fault is None:
                    session.link.estop("soak: emergency stop")
                else:
                    session.sim.inject(fault, value)
                injected += 1
                try:
                    sample = session.wait_for(lambda s: s.fault != "", DETECT_BOUND_S)
                finally:
                    if fault is not None:
                        session.sim.clear(fault)
                if sample is not None:
                    detected += 1
                    reactions_s.append(sample.unix_time_s - t_inject)
                    # The knee torque while the stop acts and after it (the torque estimate of the
                    # controller; during an encoder fault it is what the controller believed).
                    during = [sample, *session.collect(STOP_WINDOW_S)]
                    peak = max(abs(s.measured_torque_nm) for s in during)
                    peaks_nm[sample.fault] = max(peaks_nm.get(sample.fault, 0.0), peak)
                else:
                    session.wait_for(lambda s: False, 0.1)
                session.reset()
            lost = session.lost()
            unsafe = session.unsafe_samples + (injected - detected)
        finally:
            session.close()
    condition = f"{seconds:.0f} s session, torque tracking on a held leg, 200 Hz, over python-can-remote"
    return [
        _figure("faults injected", injected, "count", condition, "random faults", injected),
        _figure("faults detected", detected, "count", condition, "faults injected", injected),
        _figure(
            "max reaction time",
            max(reactions_s) * 1e3 if reactions_s else math.nan,
            "ms",
            condition,
            "stale-PDO trip (6 ticks at 200 Hz)",
            30.0,
        ),
        _figure(
            "spurious faults",
            len(spurious),
            "count",
            f"{condition}; codes {sorted(set(spurious))}",
            "faults with nothing injected",
            0,
        ),
        _figure("unsafe events", unsafe, "count", condition, "issue 5: must be", 0),
        _figure("samples lost", lost, "count", condition, "issue 5: must be", 0),
        *(
            _figure(
                f"peak knee torque, stop on {code}",
                peak,
                "N m",
                f"{condition}; |measured torque| from the fault's first sample for {STOP_WINDOW_S:g} s",
                "design torque",
                DESIGN_TORQUE_NM,
            )
            for code, peak in sorted(peaks_nm.items())
        ),
    ]


if __name__ == "__main__":
    parser = argparse.ArgumentParser(
        prog="bench_soak", description=__doc__.splitlines()[0] if __doc__ else ""
    )
    parser.add_argument("--minutes", type=float, default=1.0)
    parser.add_argument("--seed", type=int, default=5)
    options = parser.parse_args()
    for row in run(options.minutes * 60.0, options.seed):
        anchor = f"{row['anchor']} {row['anchor_value']}"
        print(f"{row['figure']:>36}: {row['value']:10.1f} {row['unit']:6} ({anchor}) {row['condition']}")
    sys.exit(0)
