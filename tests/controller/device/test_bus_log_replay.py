"""The bus-log replay on a log written here: frames encoded by canopen's own PDO maps on each profile's
EDS, written by python-can's BLF writer, read back cycle by cycle (a missing TPDO marks its cycle)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import can
import canopen
import pytest

from controller.device.bus_log_replay import replay_bus_log
from controller.device.drive_profile import DriveProfile
from controller.errors import ConfigurationError

NODE = 1


def _maps(profile: DriveProfile) -> dict[str, Any]:
    """The PDOs as the drive and the master hold them: canopen encodes the frames' data."""
    node: Any = canopen.RemoteNode(NODE, str(profile.eds_path()))
    canopen.Network().add_node(node)
    maps: dict[str, Any] = {}
    for name, pdo_set, number, objects in (
        ("tpdo1", node.tpdo, 1, profile.tpdo1_objects()),
        ("tpdo2", node.tpdo, 2, profile.tpdo2_objects()),
        ("rpdo1", node.rpdo, 1, profile.rpdo1_objects()),
    ):
        pdo = pdo_set[number]
        pdo.read(from_od=True)
        pdo.clear()
        for index, subindex in objects:
            pdo.add_variable(index, subindex)
        maps[name] = pdo
    return maps


def _frame(pdo: Any, values: tuple[int, ...], t: float) -> can.Message:
    for variable, value in zip(pdo.map, values, strict=True):
        variable.raw = value
    return can.Message(arbitration_id=pdo.cob_id, data=bytes(pdo.data), is_extended_id=False, timestamp=t)


def test_each_sync_closes_a_cycle_with_its_set_point_and_its_answers(
    tmp_path: Path, profile: DriveProfile
) -> None:
    maps = _maps(profile)
    sync = 0x80
    path = tmp_path / "session.blf"
    frames = [
        _frame(maps["rpdo1"], (0x000F, 120), 10.000),
        can.Message(arbitration_id=sync, data=b"", is_extended_id=False, timestamp=10.001),
        _frame(maps["tpdo1"], (0x0637, 4096, 250), 10.002),
        _frame(maps["tpdo2"], (118, -500), 10.003),
        _frame(maps["rpdo1"], (0x000F, -30), 10.005),
        can.Message(arbitration_id=sync, data=b"", is_extended_id=False, timestamp=10.006),
        _frame(maps["tpdo1"], (0x0637, 4100, -40), 10.007),  # its TPDO2 never comes
        can.Message(arbitration_id=sync, data=b"", is_extended_id=False, timestamp=10.011),
        _frame(maps["tpdo1"], (0x0637, 4104, 10), 10.012),
        _frame(maps["tpdo2"], (-29, -498), 10.013),
    ]
    with can.BLFWriter(str(path)) as writer:
        for msg in frames:
            writer.on_message_received(msg)
    cycles = replay_bus_log(path, profile, node_id=NODE, rated_current_ma=2000.0)
    assert [c.sync_index for c in cycles] == [0, 1, 2]
    assert [c.command.target_velocity_rpm for c in cycles] == [120, -30, -30]  # no new RPDO: the last holds
    assert cycles[1].command_rad_per_s == pytest.approx(-30 * 2 * math.pi / 60)
    first, missing, last = (c.feedback for c in cycles)
    assert (first.statusword, first.motor_position_counts, first.motor_velocity_rpm) == (0x0637, 4096, 118)
    assert first.output_position_counts == -500 and first.fresh
    assert first.current_ma == (500 if profile.current_in_per_mille else 250)  # per mille of 2 A
    assert not missing.fresh and missing.motor_position_counts == 4100 and missing.motor_velocity_rpm == 118
    assert last.fresh and last.motor_velocity_rpm == -29
    m = cycles[0].measurement
    assert m.motor_angle_rad == pytest.approx(2 * math.pi) and m.motor_velocity_rad_per_s == pytest.approx(
        118 * math.pi / 30
    )
    assert m.knee_angle_rad == pytest.approx(-500 * 2 * math.pi / 2000)
    assert cycles[1].sync_unix_s - cycles[0].sync_unix_s == pytest.approx(0.005, abs=1e-4)  # the SYNCs' times


def test_a_cia402_log_needs_the_rated_current_and_a_missing_file_is_named(
    tmp_path: Path, profile: DriveProfile
) -> None:
    with pytest.raises(ConfigurationError, match="no such file"):
        replay_bus_log(tmp_path / "absent.blf", profile)
    if profile.current_in_per_mille:
        (tmp_path / "empty.blf").write_bytes(b"")
        with pytest.raises(ConfigurationError, match="rated_current_ma"):
            replay_bus_log(tmp_path / "empty.blf", profile)
