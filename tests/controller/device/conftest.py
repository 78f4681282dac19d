"""Device-layer test fixtures: unique virtual CAN channels, a steppable clock, a drive, a master."""

from __future__ import annotations

import importlib.util
import sys
import threading
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import canopen
import pytest

from controller.device.drive_profile import CIA402, EPOS24, DriveProfile
from controller.device.epos_master import EposMaster
from controller.device.epos_objects import eds_path
from controller.device.sim_node import SimulatedEpos
from controller.settings import CanSettings

HERE = Path(__file__).parent


def _load_physics() -> Any:
    # The suite runs with --import-mode=importlib: helper modules are loaded by path.
    spec = importlib.util.spec_from_file_location("device_physics", HERE / "device_physics.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("device_physics", module)
    spec.loader.exec_module(module)
    return module


device_physics = _load_physics()


class FakeClock:
    """Simulated time shared by the drive and the master; only the test moves it."""

    def __init__(self) -> None:
        self._t = 100.0
        self._lock = threading.Lock()

    def __call__(self) -> float:
        with self._lock:
            return self._t

    def advance(self, dt_s: float) -> None:
        with self._lock:
            self._t += dt_s


@pytest.fixture
def channel() -> str:
    return f"genu-test-{uuid.uuid4().hex}"


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


@pytest.fixture
def motor() -> Any:
    return device_physics.FirstOrderMotor()


@pytest.fixture
def sim(channel: str, clock: FakeClock, motor: Any) -> Iterator[SimulatedEpos]:
    drive = SimulatedEpos(can.Bus(interface="virtual", channel=channel), motor, clock=clock)
    drive.start()
    yield drive
    drive.close()


@pytest.fixture
def remote(channel: str, sim: SimulatedEpos) -> Iterator[canopen.RemoteNode]:
    """A plain canopen master (RemoteNode) on the drive's channel."""
    network = canopen.Network()
    network.NOTIFIER_CYCLE = 0.1
    node = canopen.RemoteNode(sim.node_id, str(eds_path()))
    node.sdo.RESPONSE_TIMEOUT = 0.5
    network.add_node(node)
    network.connect(interface="virtual", channel=channel)
    yield node
    network.disconnect()


@pytest.fixture
def master(channel: str, sim: SimulatedEpos, clock: FakeClock) -> Iterator[EposMaster]:
    epos = EposMaster(CanSettings(interface="virtual", channel=channel), clock=clock)
    epos.open()
    yield epos
    epos.close()


@pytest.fixture(params=[EPOS24, CIA402], ids=["epos24", "cia402"])
def profile(request: pytest.FixtureRequest) -> DriveProfile:
    """Each drive Genu can run (GENU_DRIVE), for the tests that hold for any of them."""
    value: DriveProfile = request.param
    return value


@pytest.fixture
def any_sim(channel: str, clock: FakeClock, motor: Any, profile: DriveProfile) -> Iterator[SimulatedEpos]:
    drive = SimulatedEpos(can.Bus(interface="virtual", channel=channel), motor, clock=clock, profile=profile)
    drive.start()
    yield drive
    drive.close()


@pytest.fixture
def any_master(
    channel: str, any_sim: SimulatedEpos, clock: FakeClock, profile: DriveProfile
) -> Iterator[EposMaster]:
    epos = EposMaster(CanSettings(interface="virtual", channel=channel), clock=clock, profile=profile)
    epos.open()
    yield epos
    epos.close()
