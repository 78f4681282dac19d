"""A session's bus log read back as the controller saw it: one record per SYNC, raw and in SI.

python-can's `LogReader` reads the file (BLF or ASC, bus_log.py), and canopen decodes the frames: a
`RemoteNode` on the drive profile's own EDS with the PDO mapping Genu writes at boot (TPDO1, TPDO2,
RPDO1 of drive_profile.py, as epos_master.py maps them), fed each frame with `Network.notify`, never
connected to a bus. Each SYNC closes a cycle: the RPDO1 sent before it (the set-point of that tick)
and the TPDOs answering it (the feedback the next tick reads). A cycle whose TPDOs did not come is
kept, marked not fresh, with the previous values (as the master reports a missing set).

The feedback becomes SI through `DriveUnits`, the conversion the control chain uses; on a CiA 402
drive 0x6078 counts per mille of the rated current, which the log does not say: pass it
(`rated_current_ma`, the master's `continuous_current_limit_ma`).
"""

from __future__ import annotations

import csv
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import canopen

from controller.control.drive_units import RAD_PER_S_PER_RPM, UNITS, DriveMeasurement, DriveUnits
from controller.device import epos_objects as obj
from controller.device.drive_io import DriveCommand, DriveFeedback
from controller.device.drive_profile import EPOS24, DriveProfile
from controller.errors import ConfigurationError


@dataclass(frozen=True, slots=True)
class ReplayedCycle:
    """One SYNC of the log: the set-point sent before it and the feedback that answered it."""

    sync_index: int  # 0 for the log's first SYNC
    sync_unix_s: float  # the SYNC's time in the log
    command: DriveCommand  # RPDO1 before this SYNC (controlword, set-point in the drive's rpm)
    feedback: DriveFeedback  # TPDO1 + TPDO2 after it; `fresh` False when either did not come
    measurement: DriveMeasurement  # the feedback in SI (drive_units.py)

    @property
    def command_rad_per_s(self) -> float:
        return self.command.target_velocity_rpm * RAD_PER_S_PER_RPM


#: CSV columns, units in the names as in the telemetry export.
CSV_COLUMNS = (
    "sync_index",
    "sync_unix_s",
    "fresh",
    "controlword",
    "motor_velocity_command_rpm",
    "statusword",
    "motor_position_counts",
    "output_position_counts",
    "motor_velocity_rpm",
    "current_ma",
    "motor_angle_rad",
    "knee_angle_rad",
    "motor_velocity_rad_per_s",
    "current_a",
)


class _Decoder:
    """The drive as canopen sees it from the frames alone."""

    def __init__(self, profile: DriveProfile, node_id: int) -> None:
        self.network: Any = canopen.Network()  # no bus: frames come from the log
        self.node: Any = canopen.RemoteNode(node_id, str(profile.eds_path()))
        self.network.add_node(self.node)
        self.maps: dict[str, Any] = {}
        for name, pdo_set, number, objects in (
            ("tpdo1", self.node.tpdo, 1, profile.tpdo1_objects()),
            ("tpdo2", self.node.tpdo, 2, profile.tpdo2_objects()),
            ("rpdo1", self.node.rpdo, 1, profile.rpdo1_objects()),
        ):
            pdo = pdo_set[number]
            pdo.read(from_od=True)  # the predefined connection set's COB-IDs, from the EDS
            pdo.clear()
            for index, subindex in objects:
                pdo.add_variable(index, subindex)
            pdo.trans_type = obj.TRANSMISSION_EVERY_SYNC
            pdo.enabled = True
            pdo.subscribe()
            self.maps[name] = pdo
        self.received: set[str] = set()
        for name, pdo in self.maps.items():
            pdo.add_callback(lambda _pdo, name=name: self.received.add(name))
        sync: Any = self.node.object_dictionary[obj.SYNC_COB_ID[0]]  # a VAR: COB-ID SYNC
        self.sync_cob_id = int(sync.default if sync.default is not None else 0x80) & 0x7FF

    def values(self, name: str) -> list[int]:
        return [int(variable.raw) for variable in self.maps[name].map]


def replay_bus_log(
    path: Path,
    profile: DriveProfile = EPOS24,
    *,
    node_id: int = 1,
    rated_current_ma: float | None = None,
    units: DriveUnits = UNITS,
) -> list[ReplayedCycle]:
    """Every SYNC cycle of the log at `path`, oldest first."""
    if not path.is_file():
        raise ConfigurationError(f"bus log {path}: no such file")
    if profile.current_in_per_mille and rated_current_ma is None:
        raise ConfigurationError(
            f"rated_current_ma: a {profile.kind.value} drive counts 0x6078 per mille of it; give it"
        )
    ma_per_unit = rated_current_ma / 1000.0 if profile.current_in_per_mille and rated_current_ma else 1.0
    decoder = _Decoder(profile, node_id)
    cycles: list[ReplayedCycle] = []
    pending: tuple[int, float] | None = None  # the SYNC whose answers are being collected
    raw = [0, 0, 0, 0, 0]  # statusword, position, current, velocity, output
    command = DriveCommand(0, 0)
    command_of_pending = command

    def close_cycle() -> None:
        if pending is None:
            return
        fresh = {"tpdo1", "tpdo2"} <= decoder.received
        if "tpdo1" in decoder.received:
            raw[0], raw[1], raw[2] = decoder.values("tpdo1")
        if "tpdo2" in decoder.received:
            raw[3], raw[4] = decoder.values("tpdo2")
        current_ma = raw[2] if ma_per_unit == 1.0 else round(raw[2] * ma_per_unit)
        index, at = pending
        feedback = DriveFeedback(raw[0], raw[1], raw[3], raw[4], current_ma, at, fresh)
        cycles.append(ReplayedCycle(index, at, command_of_pending, feedback, units.measurement(feedback)))

    with can.LogReader(str(path)) as reader:
        for msg in reader:
            if msg.is_error_frame or msg.is_remote_frame or msg.arbitration_id > 0x7FF:
                continue  # not a CANopen frame (11-bit identifiers)
            if msg.arbitration_id == decoder.sync_cob_id:
                close_cycle()
                decoder.received.discard("tpdo1")
                decoder.received.discard("tpdo2")
                if "rpdo1" in decoder.received:
                    controlword, setpoint = decoder.values("rpdo1")
                    command = DriveCommand(controlword, setpoint)
                    decoder.received.discard("rpdo1")
                command_of_pending = command
                pending = (len(cycles), float(msg.timestamp))
                continue
            decoder.network.notify(msg.arbitration_id, bytearray(msg.data), float(msg.timestamp))
    close_cycle()
    return cycles


def write_csv(cycles: Iterable[ReplayedCycle], out: Path) -> int:
    """The cycles as a CSV the engineer can open (CSV_COLUMNS); returns the rows written."""
    rows = 0
    with out.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(CSV_COLUMNS)
        for c in cycles:
            f, m = c.feedback, c.measurement
            writer.writerow(
                (
                    c.sync_index, f"{c.sync_unix_s:.6f}", int(f.fresh), c.command.controlword,
                    c.command.target_velocity_rpm, f.statusword, f.motor_position_counts,
                    f.output_position_counts, f.motor_velocity_rpm, f.current_ma,
                    repr(m.motor_angle_rad), repr(m.knee_angle_rad), repr(m.motor_velocity_rad_per_s),
                    repr(m.current_a),
                )
            )  # fmt: skip
            rows += 1
    return rows
