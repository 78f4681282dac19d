"""The bus log: every frame of the master and the drive, in python-can's BLF and ASC, read back."""

from __future__ import annotations

import os
import signal
import struct
from pathlib import Path
from typing import Any

import can
import pytest

from controller.app import start_bus_log
from controller.device.bus_log import (
    BLF_CONTAINER_BYTES,
    BusLog,
    BusLogFormat,
    bus_log_path,
    session_bus_log_path,
)
from controller.device.cia402 import DriveState
from controller.device.drive_io import DriveCommand
from controller.device.epos_master import EposMaster
from controller.device.sim_node import SimulatedEpos
from controller.errors import ConfigurationError
from controller.settings import CanSettings, ControllerSettings


def _run(master: EposMaster, sim: SimulatedEpos, clock: Any, ticks: int) -> None:
    master.drive_to(DriveState.OPERATION_ENABLED)
    for _ in range(ticks):
        master.sync()
        clock.advance(0.005)
        sim.advance(0.005)
        master.wait_feedback(0.5)
        master.step(DriveState.OPERATION_ENABLED)
        master.write_command(DriveCommand(master.controlword, 1000))


@pytest.mark.parametrize("suffix", ["blf", "asc"])
def test_every_frame_is_logged_and_reads_back(
    tmp_path: Path, channel: str, master: EposMaster, sim: SimulatedEpos, clock: Any, suffix: str
) -> None:
    path = bus_log_path(tmp_path, 1_700_000_000.0, BusLogFormat(suffix))
    assert path.name == f"can-controller-20231114T221320Z.{suffix}"
    log = BusLog(CanSettings(interface="virtual", channel=channel), path)
    log.start()
    master.boot()
    _run(master, sim, clock, 40)
    last = master.read_feedback()
    log.stop()
    frames = list(can.LogReader(str(path)))
    ids = {msg.arbitration_id for msg in frames}
    # SDO both ways (boot), NMT, SYNC, RPDO1, TPDO1, TPDO2, the master's and the drive's heartbeat.
    assert {0x601, 0x581, 0x000, 0x080, 0x201, 0x181, 0x281, 0x77F} <= ids
    assert sum(msg.arbitration_id == 0x080 for msg in frames) >= 40
    tpdo1 = [msg for msg in frames if msg.arbitration_id == 0x181][-1]
    statusword, position, _ = struct.unpack("<HiH", bytes(tpdo1.data))
    assert (statusword, position) == (last.statusword, last.motor_position_counts)


def test_other_suffixes_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigurationError, match=r"\.blf or \.asc"):
        BusLog(CanSettings(interface="virtual", channel="x"), tmp_path / "log.txt")


def test_the_controller_logs_only_when_a_directory_is_set(tmp_path: Path, channel: str) -> None:
    can_settings = CanSettings(interface="virtual", channel=channel)
    assert start_bus_log(ControllerSettings(), can_settings) is None
    bus_log = start_bus_log(ControllerSettings(bus_log_dir=tmp_path, bus_log_format="asc"), can_settings)
    assert bus_log is not None and bus_log.sessions is not None  # and one file per session beside it
    assert bus_log.sessions.directory == tmp_path and bus_log.sessions.format is BusLogFormat.ASC
    bus_log.stop()
    assert bus_log.path.parent == tmp_path and bus_log.path.suffix == ".asc" and bus_log.path.exists()


def test_session_log_names_carry_the_session_and_refuse_other_text(tmp_path: Path) -> None:
    path = session_bus_log_path(tmp_path, "session-7", 1_700_000_000.0, BusLogFormat.ASC)
    assert path == tmp_path / "can-session-session-7-20231114T221320Z.asc"
    with pytest.raises(ConfigurationError, match="session"):
        session_bus_log_path(tmp_path, "../../etc/x", 1_700_000_000.0, BusLogFormat.BLF)


def test_a_killed_writer_loses_only_its_last_container(tmp_path: Path) -> None:
    path = tmp_path / "killed.blf"
    frames = 3000  # about 3 s of Genu's traffic at 200 Hz
    pid = os.fork()
    if pid == 0:  # the child writes as the bus log does, then dies without closing the file
        writer = can.BLFWriter(str(path), max_container_size=BLF_CONTAINER_BYTES)
        for i in range(frames):
            writer.on_message_received(can.Message(arbitration_id=0x181, data=bytes(8), timestamp=i * 1e-3))
        os.kill(os.getpid(), signal.SIGKILL)
    os.waitpid(pid, 0)
    read = sum(1 for _ in can.BLFReader(str(path)))
    # The unwritten container (16 KiB) and the file's buffer: about a second of traffic, never more.
    assert frames - 1100 <= read < frames


def test_a_channel_named_with_more_digits_than_blf_numbers_is_logged_on_the_files_channel(
    tmp_path: Path,
) -> None:
    # BLF numbers a channel from the trailing digits of its name, in 16 bits: a virtual bus named
    # "genu-...97923794f7764725" would otherwise end the log's thread with a struct error.
    channel = "genu-log-7764725"
    path = tmp_path / "log.blf"
    log = BusLog(CanSettings(interface="virtual", channel=channel), path)
    log.start()
    with can.Bus(interface="virtual", channel=channel) as sender:
        for i in range(5):
            sender.send(can.Message(arbitration_id=0x181, data=bytes([i]), is_extended_id=False))
    log.stop()
    assert [bytes(m.data) for m in can.LogReader(str(path))] == [bytes([i]) for i in range(5)]
