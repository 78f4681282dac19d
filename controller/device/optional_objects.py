"""Boot writes a drive may lack: read first, skip with a note when the object does not exist.

The first-generation EPOS object lists found (docs/epos24.md) have no 0x605A quick stop option code,
0x6007 abort connection option code or 0x1006 communication cycle period, and 0x2008 bit 3 is known
from the EPOS2. A drive that lacks one answers the read with SDO abort 0x06020000 (object) or
0x06090011 (sub-index); the master then skips the write and records why, instead of failing the boot.
Any other abort, or a value that does not read back, is still a configuration mismatch.

These objects need not be in the drive's EDS: they are read and written as raw bytes through canopen's
SDO client (`upload` / `download`) with their CiA 301 / CiA 402 / maxon data types.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import Enum
from typing import Any

from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from controller.device import epos_objects as obj
from controller.errors import DriveConfigurationMismatch, DriveTimeout

#: SDO aborts that mean "the drive has no such object" (CiA 301).
ABORT_OBJECT_DOES_NOT_EXIST = 0x06020000
ABORT_SUBINDEX_DOES_NOT_EXIST = 0x06090011
_ABSENT = (ABORT_OBJECT_DOES_NOT_EXIST, ABORT_SUBINDEX_DOES_NOT_EXIST)


class OptionalOutcome(Enum):
    WRITTEN = "written"  # written and read back
    ALREADY_SET = "already set"  # read back equal: nothing written
    ABSENT = "absent"  # the drive has no such object: skipped


@dataclass(frozen=True, slots=True)
class OptionalParameter:
    """One optional boot write. `set_bits` makes it a read-modify-write of those bits only."""

    address: obj.ObjectAddress
    value: int
    name: str
    struct_format: str  # little-endian struct format of the object's data type
    set_bits: int | None = None

    def wanted(self, current: int) -> int:
        """The value to write given what the drive holds now."""
        return current | self.set_bits if self.set_bits is not None else self.value

    def label(self) -> str:
        index, subindex = self.address
        return f"0x{index:04X}:{subindex:02X} {self.name}"


def optional_parameters(velocity_quantised_per_ms: bool = True) -> tuple[OptionalParameter, ...]:
    """What the master writes when the drive has it (values of CiA 402 sec. 10.3 and the EPOS2 spec).

    0x2008 is maxon's: only for a drive that measures velocity per ms without its bit 3.
    """
    options = (
        # 2: slow down on the quick stop ramp, then switch on disabled.
        OptionalParameter(obj.QUICK_STOP_OPTION_CODE, 2, "quick stop option code", "<h"),
        # 1: a lost master (heartbeat, NMT) is a malfunction: fault reaction.
        OptionalParameter(obj.ABORT_CONNECTION_OPTION_CODE, 1, "abort connection option code", "<h"),
        OptionalParameter(
            obj.MISCELLANEOUS_CONFIGURATION,
            obj.MISC_MEASURE_MAIN_SPEED_EXACTLY,
            "miscellaneous configuration (measure main sensor speed exactly)",
            "<H",
            set_bits=obj.MISC_MEASURE_MAIN_SPEED_EXACTLY,
        ),
    )
    return options if velocity_quantised_per_ms else options[:2]


def comm_cycle_parameter(loop_period_s: float) -> OptionalParameter:
    """0x1006 in us: informative for the drive (it runs on SYNC), absent from the first-gen lists."""
    period_us = round(loop_period_s * 1e6)
    return OptionalParameter(obj.COMM_CYCLE_PERIOD, period_us, "communication cycle period", "<I")


def read_raw(sdo: Any, parameter: OptionalParameter) -> int | None:
    """The object's value, or None when the drive has no such object. Never writes."""
    index, subindex = parameter.address
    try:
        data = sdo.upload(index, subindex)
    except SdoAbortedError as exc:
        if exc.code in _ABSENT:
            return None
        raise DriveConfigurationMismatch(
            f"{parameter.label()}: read refused (SDO abort 0x{exc.code:08X})"
        ) from exc
    except SdoCommunicationError as exc:
        raise DriveTimeout(f"{parameter.label()}: no SDO answer ({exc})") from exc
    size = struct.calcsize(parameter.struct_format)
    if len(data) < size:
        raise DriveConfigurationMismatch(
            f"{parameter.label()}: answered {len(data)} bytes, its type has {size}"
        )
    return int(struct.unpack_from(parameter.struct_format, data)[0])


def write_optional(sdo: Any, parameter: OptionalParameter) -> OptionalOutcome:
    """Read, write when different, read back. Absent objects are skipped, never written."""
    current = read_raw(sdo, parameter)
    if current is None:
        return OptionalOutcome.ABSENT
    wanted = parameter.wanted(current)
    if current == wanted:
        return OptionalOutcome.ALREADY_SET
    index, subindex = parameter.address
    try:
        sdo.download(index, subindex, struct.pack(parameter.struct_format, wanted))
    except SdoAbortedError as exc:
        raise DriveConfigurationMismatch(
            f"{parameter.label()}: drive refused {wanted} (SDO abort 0x{exc.code:08X})"
        ) from exc
    except SdoCommunicationError as exc:
        raise DriveTimeout(f"{parameter.label()}: no SDO answer ({exc})") from exc
    read = read_raw(sdo, parameter)
    if read != wanted:
        raise DriveConfigurationMismatch(f"{parameter.label()}: wrote {wanted}, read back {read}")
    return OptionalOutcome.WRITTEN
