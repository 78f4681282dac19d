"""`genu doctor`: a read-only probe of a drive before its first enable.

It reads, by SDO upload only, the drive's identity, firmware version and encoder configuration and
every object the master would write at boot, compares each with the value Genu would write, works out
the bus load Genu's exchange will cause at the chosen rate, and gives a verdict naming every
mismatch. It sends no SDO download, no NMT command, no PDO and no SYNC: the drive is left exactly as
it was (tests/controller/device/test_doctor.py counts the drive's writes and NMT transitions).
"""

from __future__ import annotations

import argparse
import math
import struct
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum
from typing import Any

import canopen
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from controller.device import epos_objects as obj
from controller.device.drive_configuration import DriveConfiguration
from controller.device.drive_profile import EPOS24, DriveProfile, drive_profile
from controller.device.optional_objects import ABORT_OBJECT_DOES_NOT_EXIST, ABORT_SUBINDEX_DOES_NOT_EXIST
from controller.errors import ConfigurationError
from controller.modes import DriveKind
from controller.settings import CanSettings, DriveSettings, load

#: maxon motor ag (CiA vendor id), 0x1018:01.
MAXON_VENDOR_ID = 0x000000FB
#: Bus load above this leaves too little room for SDO, EMCY and a second node's traffic.
BUS_LOAD_LIMIT = 0.5


class CheckState(Enum):
    MATCH = "match"  # holds the value Genu writes
    WILL_WRITE = "will write"  # present, differs: the boot writes it
    ABSENT_OPTIONAL = "absent (optional: skipped at boot)"
    MISSING = "missing"  # required and absent: the boot would fail
    UNREADABLE = "unreadable"  # another SDO abort
    INFO = "read"  # read for the report only


class Verdict(Enum):
    READY = "ready: Genu can boot this drive"
    NOT_READY = "not ready"


@dataclass(frozen=True, slots=True)
class ObjectCheck:
    label: str
    state: CheckState
    actual: int | None
    expected: int | None  # the value Genu writes; None for objects only read

    def line(self) -> str:
        identity = self.label.startswith(("0x1018", "0x2003"))
        actual = "-" if self.actual is None else f"0x{self.actual:08X}" if identity else str(self.actual)
        expected = "" if self.expected is None else f" (Genu writes {self.expected})"
        return f"{self.label:<66} {self.state.value:<36} {actual}{expected}"


@dataclass(frozen=True, slots=True)
class BusLoad:
    bits_per_second: float
    bitrate: int

    @property
    def fraction(self) -> float:
        return self.bits_per_second / self.bitrate


@dataclass(frozen=True, slots=True)
class DoctorReport:
    checks: tuple[ObjectCheck, ...]
    bus_load: BusLoad
    mismatches: tuple[str, ...]

    @property
    def verdict(self) -> Verdict:
        return Verdict.NOT_READY if self.mismatches else Verdict.READY

    def text(self) -> str:
        lines = [check.line() for check in self.checks]
        lines.append(
            f"bus load at the chosen rate: {self.bus_load.bits_per_second / 1000:.1f} kbit/s of "
            f"{self.bus_load.bitrate / 1000:.0f} kbit/s ({100 * self.bus_load.fraction:.1f} %, "
            f"limit {100 * BUS_LOAD_LIMIT:.0f} %)"
        )
        lines.append(f"verdict: {self.verdict.value}")
        lines += [f"  mismatch: {m}" for m in self.mismatches]
        return "\n".join(lines)


def frame_bits(data_bytes: int) -> int:
    """Worst-case bits of a standard CAN data frame with bit stuffing (Davis et al. 2007, eq. 2)."""
    if not 0 <= data_bytes <= 8:
        raise ValueError(f"data_bytes={data_bytes} must lie in 0..8")
    return 47 + 8 * data_bytes + (34 + 8 * data_bytes - 1) // 4


def bus_load(config: DriveConfiguration, bitrate: int) -> BusLoad:
    """Genu's traffic: per tick RPDO1 (6 bytes), SYNC (0), TPDO1 and TPDO2 (8 each); heartbeats."""
    rate_hz = 1.0 / config.loop_period_s
    per_tick = frame_bits(6) + frame_bits(0) + 2 * frame_bits(8)
    heartbeats = frame_bits(1) * (
        1000.0 / config.controller_heartbeat_ms + 1000.0 / config.drive_heartbeat_ms
    )
    return BusLoad(per_tick * rate_hz + heartbeats, bitrate)


def _upload(sdo: Any, address: obj.ObjectAddress) -> bytes | int:
    """The raw bytes, or the SDO abort code."""
    index, subindex = address
    try:
        return bytes(sdo.upload(index, subindex))
    except SdoAbortedError as exc:
        return int(exc.code)


def _label(address: obj.ObjectAddress, name: str) -> str:
    return f"0x{address[0]:04X}:{address[1]:02X} {name}"


def _decode(data: bytes, fmt: str) -> int:
    size = struct.calcsize(fmt)
    return int(struct.unpack_from(fmt, data.ljust(size, b"\0"))[0])


def _format_of(od: Any, address: obj.ObjectAddress) -> str:
    index, subindex = address
    entry = od[index]
    var = entry if not subindex and not hasattr(entry, "subindices") else entry[subindex]
    fmt: str = var.STRUCT_TYPES[var.data_type].format
    return "<" + fmt.lstrip("<>=!@")


def probe(
    sdo: Any, od: Any, config: DriveConfiguration, bitrate: int, profile: DriveProfile = EPOS24
) -> DoctorReport:
    """Read and compare; never writes. `od` gives the data types of the objects in Genu's EDS."""
    checks: list[ObjectCheck] = []
    mismatches: list[str] = []

    def read(
        address: obj.ObjectAddress, name: str, fmt: str, *, expected: int | None, required: bool
    ) -> int | None:
        raw = _upload(sdo, address)
        label = _label(address, name)
        if isinstance(raw, int):
            absent = raw in (ABORT_OBJECT_DOES_NOT_EXIST, ABORT_SUBINDEX_DOES_NOT_EXIST)
            if absent and not required:
                checks.append(ObjectCheck(label, CheckState.ABSENT_OPTIONAL, None, expected))
            else:
                state = CheckState.MISSING if absent else CheckState.UNREADABLE
                checks.append(ObjectCheck(label, state, None, expected))
                mismatches.append(f"{label}: {state.value} (SDO abort 0x{raw:08X})")
            return None
        value = _decode(raw, fmt)
        if expected is None:
            state = CheckState.INFO
        else:
            state = CheckState.MATCH if value == expected else CheckState.WILL_WRITE
        checks.append(ObjectCheck(label, state, value, expected))
        return value

    for address, name in (
        (obj.IDENTITY_VENDOR, "vendor id"),
        (obj.IDENTITY_PRODUCT, "product code"),
        (obj.IDENTITY_REVISION, "revision number"),
        (obj.IDENTITY_SERIAL, "serial number"),
    ):
        value = read(address, name, "<I", expected=None, required=True)
        maxon = profile.kind is DriveKind.EPOS24
        if maxon and address == obj.IDENTITY_VENDOR and value is not None and value != MAXON_VENDOR_ID:
            mismatches.append(
                f"{_label(address, name)}: 0x{value:08X} is not maxon (0x{MAXON_VENDOR_ID:08X})"
            )
    if profile.kind is DriveKind.EPOS24:
        _maxon_objects(read, mismatches)
    else:
        knee = "knee encoder (additional position actual value)"
        read(profile.knee_encoder, knee, "<i", expected=None, required=True)

    for address, value, name in config.parameters(profile):
        read(address, name, _format_of(od, address), expected=value, required=True)
    for parameter in config.optional(profile):
        current = read(
            parameter.address, parameter.name, parameter.struct_format, expected=None, required=False
        )
        if current is not None:
            # Replace the INFO line with the comparison against what the boot would make of it.
            wanted = parameter.wanted(current)
            state = CheckState.MATCH if current == wanted else CheckState.WILL_WRITE
            checks[-1] = ObjectCheck(parameter.label(), state, current, wanted)
    velocity_exact = next(
        (c.actual for c in checks if c.label.startswith("0x2008:00") and c.actual is not None), None
    )
    quantised = velocity_exact is None or not velocity_exact & obj.MISC_MEASURE_MAIN_SPEED_EXACTLY
    if profile.velocity_quantised_per_ms and quantised:
        step = obj.velocity_step_rpm(obj.MOTOR_COUNTS_PER_REV)
        checks.append(
            ObjectCheck(
                f"0x606C velocity actual: quantised to {step:.2f} rpm until 0x2008 bit 3 is set",
                CheckState.INFO,
                None,
                None,
            )
        )
    load = bus_load(config, bitrate)
    if load.fraction > BUS_LOAD_LIMIT:
        mismatches.append(f"bus load {100 * load.fraction:.1f} % exceeds {100 * BUS_LOAD_LIMIT:.0f} %")
    return DoctorReport(tuple(checks), load, tuple(mismatches))


def _maxon_objects(read: Any, mismatches: list[str]) -> None:
    """The EPOS's versions, encoder configuration and digital position input (docs/epos24.md)."""
    read(obj.SOFTWARE_VERSION, "software version", "<H", expected=None, required=False)
    read(obj.HARDWARE_VERSION, "hardware version", "<H", expected=None, required=False)
    pulses = read(
        obj.ENCODER_PULSES_PER_REV, "motor encoder pulses per revolution", "<H", expected=None, required=True
    )
    if pulses is not None and 4 * pulses != obj.MOTOR_COUNTS_PER_REV:
        mismatches.append(
            f"{_label(obj.ENCODER_PULSES_PER_REV, 'motor encoder pulses')}: {pulses} x 4 = "
            f"{4 * pulses} qc/rev, the orthosis has {obj.MOTOR_COUNTS_PER_REV}"
        )
    read(obj.POSITION_SENSOR_TYPE, "position sensor type", "<H", expected=None, required=False)
    read(
        obj.OUTPUT_ENCODER_OBJECT, "knee encoder (digital position input)", "<i", expected=None, required=True
    )
    for sub, name in ((4, "digital position input polarity"), (5, "digital position input offset")):
        read(
            (obj.OUTPUT_ENCODER_OBJECT[0], sub),
            name,
            "<B" if sub == 4 else "<i",
            expected=None,
            required=False,
        )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="genu doctor", description=__doc__.splitlines()[0])
    parser.add_argument("--rate-hz", type=float, default=200.0, help="the loop rate Genu will run (Hz)")
    parser.add_argument("--interface", help="python-can interface (default GENU_CAN_INTERFACE)")
    parser.add_argument("--channel", help="python-can channel (default GENU_CAN_CHANNEL)")
    parser.add_argument("--node-id", type=int, help="the drive's node id (default GENU_CAN_NODE_ID)")
    parser.add_argument("--timeout-s", type=float, default=0.5, help="SDO answer timeout")
    kinds = [kind.value for kind in DriveKind]
    parser.add_argument("--drive", choices=kinds, help="drive profile (default GENU_DRIVE)")
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    overrides = {
        k: v
        for k, v in (("interface", args.interface), ("channel", args.channel), ("node_id", args.node_id))
        if v is not None
    }
    can_settings = CanSettings(**overrides)
    if not (math.isfinite(args.rate_hz) and 100.0 <= args.rate_hz <= 1000.0):
        raise ConfigurationError(f"--rate-hz={args.rate_hz} must lie in [100, 1000] Hz")
    config = DriveConfiguration(loop_period_s=1.0 / args.rate_hz)
    profile = drive_profile(DriveKind(args.drive) if args.drive else load(DriveSettings).drive)
    network: Any = canopen.Network()
    node: Any = canopen.RemoteNode(can_settings.node_id, str(profile.eds_path()))
    node.sdo.RESPONSE_TIMEOUT = args.timeout_s
    network.add_node(node)
    network.connect(
        interface=can_settings.interface, channel=can_settings.channel, bitrate=can_settings.bitrate
    )
    try:
        report = probe(node.sdo, node.object_dictionary, config, can_settings.bitrate, profile)
    except SdoCommunicationError as exc:
        print(
            f"genu doctor: drive {can_settings.node_id} does not answer SDO ({exc}): "
            "absent, another node id, or NMT stopped",
            file=sys.stderr,
        )
        return 1
    finally:
        network.disconnect()
    where = f"{can_settings.interface} {can_settings.channel}"
    print(f"drive {can_settings.node_id} ({profile.kind.value}) on {where}, {args.rate_hz:g} Hz")
    print(report.text())
    return 0 if report.verdict is Verdict.READY else 1
