"""`genu sim` in its own process; controllers on python-can-remote over loopback."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import can
import canopen
import pytest
import zmq
from canopen.sdo.exceptions import SdoAbortedError

from controller import processes
from controller.device.cia402 import DriveState
from controller.device.drive_io import DriveCommand
from controller.device.epos_master import EposMaster
from controller.device.epos_objects import eds_path
from controller.device.sim_control import SimControlClient
from controller.device.sim_node import SimFault, SimulatedEpos
from controller.device.sim_process import _serve_control, control_socket, default_physics
from controller.device.sim_process import main as sim_main
from controller.errors import CommandRejected, ConfigurationError, DeviceError, DriveTimeout
from controller.modes import PatientBehaviour
from controller.settings import CanSettings, SimulatorSettings

HERE = Path(__file__).parent


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(HERE), env.get("PYTHONPATH", "")])
    return env


def _read_line(proc: subprocess.Popen[str], timeout_s: float) -> str:
    box: list[str] = []
    reader = threading.Thread(target=lambda: box.append(proc.stdout.readline() if proc.stdout else ""))
    reader.start()
    reader.join(timeout_s)
    return box[0] if box else ""


@dataclass
class SimProcess:
    sim: processes.SimProcess

    @property
    def channel(self) -> str:
        return self.sim.channel

    @property
    def client(self) -> SimControlClient:
        return SimControlClient(self.sim.control_endpoint, timeout_s=2.0)


@pytest.fixture
def sim_process(tmp_path: Path) -> Iterator[SimProcess]:
    sim = processes.start_sim(
        log_path=tmp_path / "sim.log",
        args=(
            "--channel", f"genu-xproc-{uuid.uuid4().hex}",
            "--physics", "device_physics:make",
            "--behaviour", "compliant",
        ),
        env=_env(),
        timeout_s=15.0,
    )  # fmt: skip
    try:
        yield SimProcess(sim)
    finally:
        code = processes.stop_sim(sim, signal.SIGTERM, timeout_s=5.0)
    assert code == 0, sim.log()  # clean shutdown on SIGTERM


def test_master_over_remote_boots_enables_and_exchanges_pdos(sim_process: SimProcess) -> None:
    master = EposMaster(CanSettings(interface="remote", channel=sim_process.channel))
    master.open()
    try:
        master.boot()
        master.drive_to(DriveState.OPERATION_ENABLED)
        fresh = 0
        for _ in range(60):
            master.sync()
            feedback = master.wait_feedback(0.05)
            fresh += feedback.fresh
            master.step(DriveState.OPERATION_ENABLED)
            master.write_command(DriveCommand(master.controlword, 1200))
            time.sleep(0.004)
        # Most sets answer their SYNC within 50 ms even on a loaded machine; timing belongs to the bench.
        assert fresh >= 30
        assert feedback.motor_velocity_rpm == pytest.approx(1200, abs=20)
        status = sim_process.client.status()
        assert status["drive_state"] == "operation_enabled"
        assert status["power_stage_on"]
        # A plain canopen client on the same remote bus sees SDO aborts from the other process.
        network = canopen.Network()
        node = network.add_node(1, str(eds_path()))
        network.connect(interface="remote", channel=sim_process.channel)
        try:
            with pytest.raises(SdoAbortedError) as info:
                node.sdo[0x6041].raw = 0
            assert info.value.code == 0x06010002
        finally:
            network.disconnect()
    finally:
        master.close()


def test_control_endpoint(sim_process: SimProcess) -> None:
    client = sim_process.client
    assert client.status()["nmt_state"] == "PRE_OPERATIONAL"
    assert client.status()["patient_behaviour"] == "compliant"  # as `--behaviour` chose at start
    with pytest.raises(CommandRejected) as info:
        client._call({"op": "inject", "fault": "gremlins"})
    assert info.value.field == "fault" and "bus_silence" in info.value.reason
    with pytest.raises(CommandRejected) as info:
        client.inject(SimFault.DROP_FRAMES, 2.0)
    assert info.value.field == "value"
    with pytest.raises(CommandRejected) as info:
        client._call({"op": "set_behaviour", "behaviour": "asleep"})
    assert info.value.field == "behaviour"
    with pytest.raises(CommandRejected) as info:
        client._call({"op": "frobnicate"})
    assert info.value.field == "op"
    client.set_behaviour(PatientBehaviour.WALKER)
    assert client.status()["patient_behaviour"] == "walker"
    client.inject(SimFault.OVER_CURRENT)
    status = client.status()
    assert status["drive_state"] == "fault" and status["error_name"] == "OVER_CURRENT"
    assert status["faults_injected"] == ["over_current"]
    client.clear()
    assert client.status()["faults_injected"] == []


def test_control_client_times_out_without_a_simulator() -> None:
    client = SimControlClient(f"tcp://127.0.0.1:{_free_port()}", timeout_s=0.2)
    with pytest.raises(DriveTimeout):
        client.status()
    with pytest.raises(ConfigurationError, match="loopback"):
        SimControlClient("tcp://192.168.1.2:5000")


def test_killed_master_process_stops_the_drive_within_150_ms(sim_process: SimProcess) -> None:
    master = subprocess.Popen(
        [sys.executable, str(HERE / "master_process.py"), sim_process.channel, "2000"],
        stdout=subprocess.PIPE,
        text=True,
        env=_env(),
    )
    try:
        assert _read_line(master, 15.0).startswith("running")
        status = sim_process.client.status()
        assert status["power_stage_on"] and status["current_a"] > 0
        killed_at = time.time()  # the simulator's clock too: its status says when, on time.time()
        master.kill()
        master.wait()
        stopped_after = None
        while time.time() - killed_at < 1.0:
            status = sim_process.client.status()
            if status["current_a"] == 0.0 and not status["power_stage_on"]:
                # When the drive switched its power stage off, not when this process got to ask.
                stopped_after = status["unix_time_s"] - status["power_stage_off_for_s"] - killed_at
                break
            time.sleep(0.002)
        assert stopped_after is not None, status
        assert 0.0 < stopped_after < 0.150, stopped_after
        assert status["error_name"] == "CAN_LIFE_GUARD"
    finally:
        if master.poll() is None:
            master.kill()
            master.wait()


def test_sim_listens_on_loopback_only() -> None:
    with pytest.raises(ConfigurationError, match="loopback"):
        sim_main(["--host", "10.1.2.3"])
    with pytest.raises(ConfigurationError, match="loopback only"):
        sim_main(["--port", str(_free_port()), "--control-endpoint", "tcp://0.0.0.0:5999"])


def test_sim_reports_a_busy_port() -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(ConfigurationError, match=f"port={port}: cannot listen"):
            sim_main(["--port", str(port)])


def test_the_control_endpoint_stops_once_the_drive_thread_has_ended() -> None:
    """A node whose only receiver died must not go on answering status as if it ran."""
    sim = SimulatedEpos(
        can.Bus(interface="virtual", channel=f"genu-dead-drive-{uuid.uuid4().hex}"),
        default_physics(SimulatorSettings()),
    )
    dead = threading.Thread(target=lambda: None)
    dead.start()
    dead.join()
    context = zmq.Context()
    sock, auth = control_socket(context, f"tcp://127.0.0.1:{processes.free_port()}")
    try:
        with pytest.raises(DeviceError, match="drive's thread ended"):
            _serve_control(sim, sock, threading.Event(), dead)
    finally:
        sock.close()
        auth.stop()
        context.term()
        sim.close()
