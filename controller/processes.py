"""Start, watch and stop a group of Genu processes (the demo, integration tests).

Children run in their own process group so that Ctrl-C reaches them through us, in order: the
backend first (it stops the session), then the controller (it disables the drive), then the
simulated EPOS.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from controller.errors import GenuError
from controller.link.endpoints import LinkEndpoints


class ProcessGroupError(GenuError):
    """A child process failed to start or died."""


@dataclass(frozen=True)
class ChildSpec:
    name: str
    argv: tuple[str, ...]
    env: Mapping[str, str] = field(default_factory=dict)
    ready_port: int | None = None  # TCP port on 127.0.0.1 that answers once the child is ready
    log_path: Path | None = None


def genu_argv(*args: str) -> tuple[str, ...]:
    """The argv that runs `genu ARGS` with this interpreter (works without the entry point on PATH)."""
    return (sys.executable, "-m", "controller.cli", *args)


def free_ports(count: int, avoid: set[int] | None = None) -> list[int]:
    """`count` distinct free TCP ports on 127.0.0.1 (held open together so none repeats)."""
    sockets: list[socket.socket] = []
    ports: list[int] = []
    try:
        while len(ports) < count:
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sockets.append(s)
            s.bind(("127.0.0.1", 0))
            port = int(s.getsockname()[1])
            if port not in (avoid or set()):
                ports.append(port)
        return ports
    finally:
        for s in sockets:
            s.close()


def free_port() -> int:
    return free_ports(1)[0]


def port_open(port: int, host: str = "127.0.0.1") -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.settimeout(0.2)
        return s.connect_ex((host, port)) == 0


def stop_in_reverse(procs: Sequence[subprocess.Popen[bytes] | None], timeout_s: float = 10.0) -> None:
    """SIGINT each running child, the last started first (a controller before its drive), and kill
    one that has not exited within `timeout_s`."""
    for proc in reversed(procs):
        if proc is not None and proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


class ProcessGroup:
    """Children started in order and stopped in reverse order."""

    def __init__(self) -> None:
        self._children: list[tuple[ChildSpec, subprocess.Popen[bytes]]] = []

    def start(self, spec: ChildSpec, timeout_s: float = 30.0) -> subprocess.Popen[bytes]:
        env = {**os.environ, **spec.env}
        out = open(spec.log_path, "ab") if spec.log_path else None  # noqa: SIM115 - lives with the child
        proc = subprocess.Popen(spec.argv, env=env, stdout=out, stderr=subprocess.STDOUT if out else None)
        self._children.append((spec, proc))
        if spec.ready_port is not None:
            deadline = time.monotonic() + timeout_s
            while not port_open(spec.ready_port):
                if proc.poll() is not None:
                    raise ProcessGroupError(f"{spec.name} exited with code {proc.returncode} at start")
                if time.monotonic() > deadline:
                    raise ProcessGroupError(
                        f"{spec.name} did not open port {spec.ready_port} within {timeout_s} s"
                    )
                time.sleep(0.05)
        return proc

    def dead(self) -> list[tuple[str, int]]:
        return [(s.name, p.returncode) for s, p in self._children if p.poll() is not None]

    def stop(self, timeout_s: float = 8.0) -> None:
        stop_in_reverse([proc for _spec, proc in self._children], timeout_s)
        self._children.clear()

    def __enter__(self) -> ProcessGroup:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


#: What `genu sim` prints once it serves CAN clients (controller/device/sim_process.py).
SIM_READY_LINE = "genu sim: ready"


@dataclass(frozen=True)
class SimProcess:
    """A running `genu sim`: its process, python-can-remote channel and control endpoint."""

    proc: subprocess.Popen[bytes]
    port: int
    control_endpoint: str
    log_path: Path
    temporary_log: bool = False  # made by start_sim; removed by stop_sim

    @property
    def channel(self) -> str:
        """The `channel` for python-can's `interface="remote"`."""
        return f"ws://127.0.0.1:{self.port}/"

    def log(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""


def simulated_stack_env(
    *,
    sim_port: int,
    endpoints: LinkEndpoints,
    calibration_dir: Path,
    sim_control: str | None = None,
) -> dict[str, str]:
    """The environment that points `genu controller` at a `genu sim` on loopback `sim_port` (its
    python-can-remote CAN server) and puts the link on `endpoints`, for the controller that binds
    them and the backend that connects to them; with `sim_control`, the simulator's control
    endpoint too. The demo, the benches and the integration tests start their stacks from it."""
    env = {
        "GENU_CAN_INTERFACE": "remote",
        "GENU_CAN_CHANNEL": f"ws://127.0.0.1:{sim_port}/",
        "GENU_CALIBRATION_DIR": str(calibration_dir),
    }
    for name, url in (
        ("COMMAND", endpoints.command),
        ("TELEMETRY", endpoints.telemetry),
        ("ESTOP", endpoints.estop),
    ):
        env[f"GENU_LINK_{name}_ENDPOINT"] = url
        env[f"GENU_CONTROLLER_{name}_ENDPOINT"] = url
    if sim_control is not None:
        env["GENU_SIM_CONTROL_ENDPOINT"] = sim_control
    return env


def start_sim(
    *,
    log_path: Path | None = None,
    port: int | None = None,
    control_port: int | None = None,
    args: Sequence[str] = (),
    env: Mapping[str, str] | None = None,
    timeout_s: float = 30.0,
) -> SimProcess:
    """Start `genu sim` on free loopback ports and wait until it says it is ready.

    `args` go to `genu sim` after the ports (e.g. "--behaviour", "held"); `env` replaces the
    environment. Output goes to `log_path` (a temporary file if None). Ready means the ready line
    is in the log: the CAN server then accepts clients with its threads already at their priority,
    which an open port alone does not show. Raises ProcessGroupError if it exits or times out.
    """
    ports = free_ports(2)
    port = ports[0] if port is None else port
    control_port = ports[1] if control_port is None else control_port
    control = f"tcp://127.0.0.1:{control_port}"
    temporary = log_path is None
    if log_path is None:
        handle, name = tempfile.mkstemp(prefix="genu-sim-", suffix=".log")
        os.close(handle)
        log_path = Path(name)
    argv = genu_argv("sim", "--port", str(port), "--control-endpoint", control, *args)
    with log_path.open("wb") as out:
        proc = subprocess.Popen(argv, env=dict(env) if env is not None else None,
                                stdout=out, stderr=subprocess.STDOUT)  # fmt: skip
    sim = SimProcess(proc, port, control, log_path, temporary)
    deadline = time.monotonic() + timeout_s
    while SIM_READY_LINE not in sim.log():
        if proc.poll() is not None:
            raise ProcessGroupError(f"genu sim exited with code {proc.returncode} at start: {sim.log()}")
        if time.monotonic() > deadline:
            stop_sim(sim)
            raise ProcessGroupError(f"genu sim was not ready within {timeout_s:g} s: {sim.log()}")
        time.sleep(0.02)
    return sim


def stop_sim(sim: SimProcess, sig: signal.Signals = signal.SIGINT, timeout_s: float = 10.0) -> int:
    """Stop `genu sim` with `sig` (killed after `timeout_s`); its exit code (negative if killed)."""
    if sim.proc.poll() is None:
        sim.proc.send_signal(sig)
        try:
            sim.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            sim.proc.kill()
            sim.proc.wait()
    if sim.temporary_log:
        sim.log_path.unlink(missing_ok=True)
    return sim.proc.returncode


@contextmanager
def running_sim(
    *,
    log_path: Path | None = None,
    args: Sequence[str] = (),
    env: Mapping[str, str] | None = None,
    timeout_s: float = 30.0,
) -> Iterator[SimProcess]:
    """`start_sim` for a with-block; stopped with SIGINT at the end."""
    sim = start_sim(log_path=log_path, args=args, env=env, timeout_s=timeout_s)
    try:
        yield sim
    finally:
        stop_sim(sim)


def wait_for_first_exit(group: ProcessGroup) -> tuple[str, int]:
    """Block until a child exits; return its name and code."""
    while True:
        dead = group.dead()
        if dead:
            return dead[0]
        time.sleep(0.2)
