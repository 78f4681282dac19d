"""The reference torque sensor channel: a CiA 404 node on the drive's bus, read on every SYNC."""

from __future__ import annotations

import math
import time
import uuid
from collections.abc import Iterator

import can
import canopen
import pytest

from controller.device.torque_sensor import SimulatedTorqueSensor, TorqueSensorReader
from controller.errors import ConfigurationError, DriveConfigurationMismatch, DriveTimeout


@pytest.fixture
def networks() -> Iterator[tuple[canopen.Network, canopen.Network]]:
    channel = f"genu-torque-sensor-{uuid.uuid4().hex}"
    pair = (canopen.Network(can.Bus(interface="virtual", channel=channel)) for _ in range(2))
    sim, controller = next(pair), next(pair)
    sim.connect()
    controller.connect()
    yield sim, controller
    sim.disconnect()
    controller.disconnect()


def wait_for(predicate: object, timeout_s: float = 1.0) -> None:
    assert callable(predicate)
    end = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < end, "condition not met"
        time.sleep(0.001)


def test_each_sync_carries_the_torque_and_old_readings_are_not_used(
    networks: tuple[canopen.Network, canopen.Network],
) -> None:
    sim, controller = networks
    truth = [1.25]
    sensor = SimulatedTorqueSensor(sim, 2, lambda: truth[0])
    sim.subscribe(0x80, lambda *_: sensor.on_sync())
    now = [0.0]
    reader = TorqueSensorReader(controller, 2, scale_nm=-1.0, clock=lambda: now[0])
    reader.open()
    assert math.isnan(reader.torque_nm())  # nothing received yet
    for value in (1.25, -3.5):
        truth[0] = value
        controller.sync.transmit()
        wait_for(lambda v=value: reader.torque_nm() == pytest.approx(-v))  # mounted the other way
    now[0] += 0.051  # older than the allowed age: refused, not held
    assert math.isnan(reader.torque_nm())


def test_a_missing_or_wrong_node_is_refused_at_start(
    networks: tuple[canopen.Network, canopen.Network],
) -> None:
    sim, controller = networks
    with pytest.raises(DriveTimeout, match="node 5"):
        TorqueSensorReader(controller, 5).open()
    # A node that answers with another device type (here: the sensor's dictionary changed).
    impostor = SimulatedTorqueSensor(sim, 6, lambda: 0.0)
    impostor._node.sdo[0x1000].raw = 0x00020192  # CiA 402, a drive
    with pytest.raises(DriveConfigurationMismatch, match="not CiA 404"):
        TorqueSensorReader(controller, 6).open()
    with pytest.raises(ConfigurationError, match="torque_sensor_scale_nm"):
        TorqueSensorReader(controller, 7, scale_nm=0.0)
