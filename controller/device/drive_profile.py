"""What differs between the drives Genu can run: one `DriveProfile` per `DriveKind` (GENU_DRIVE).

The master (epos_master.py) and the simulated node (sim_node.py) take the same profile, so the same
code path runs the maxon EPOS 24/5 and any CiA 402 drive:

- EPOS 24/5 (first generation): velocity mode −2 with the set-point in 0x206B, current in mA,
  the knee encoder on the digital position input 0x2300:01 (docs/epos24.md).
- Generic CiA 402 (e.g. an EPOS4): cyclic synchronous velocity (mode 9, CiA 402-2) with the
  set-point in 0x60FF, current actual 0x6078 in per mille of the motor rated current 0x6075, the
  knee encoder in "additional position actual value" 0x60E4:01, current limits as 0x6075 (rated,
  mA) and 0x6073 (max current, per mille of rated). Its EDS is cia402.eds.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from controller.device import epos_objects as obj
from controller.modes import DriveKind

#: CiA 402 objects of the generic profile (CiA 402-2; docs/epos24.md, "The generic CiA 402 drive").
MOTOR_RATED_CURRENT: obj.ObjectAddress = (0x6075, 0)  # U32, mA
MAX_CURRENT: obj.ObjectAddress = (0x6073, 0)  # U16, per mille of the rated current
ADDITIONAL_POSITION_ACTUAL: obj.ObjectAddress = (0x60E4, 1)  # I32, second encoder
CYCLIC_SYNCHRONOUS_VELOCITY = 9


@dataclass(frozen=True, slots=True)
class DriveProfile:
    kind: DriveKind
    eds_name: str
    #: 0x6060 value Genu runs in, and the object carrying the velocity set-point (rpm).
    velocity_mode: int
    velocity_setpoint: obj.ObjectAddress
    knee_encoder: obj.ObjectAddress
    #: 0x6078 in mA (EPOS) or in per mille of the rated current (CiA 402).
    current_in_per_mille: bool
    #: Every 0x6060 value the drive accepts.
    mode_values: frozenset[int]
    #: 0x606C from count differences per ms unless 0x2008 bit 3 is set (the EPOS).
    velocity_quantised_per_ms: bool

    def eds_path(self) -> Path:
        return Path(str(resources.files("controller.device").joinpath(self.eds_name)))

    def rpdo1_objects(self) -> tuple[obj.ObjectAddress, ...]:
        return (obj.CONTROLWORD, self.velocity_setpoint)

    def tpdo1_objects(self) -> tuple[obj.ObjectAddress, ...]:
        return (obj.STATUSWORD, obj.POSITION_ACTUAL, obj.CURRENT_ACTUAL)

    def tpdo2_objects(self) -> tuple[obj.ObjectAddress, ...]:
        return (obj.VELOCITY_ACTUAL, self.knee_encoder)


EPOS24 = DriveProfile(
    kind=DriveKind.EPOS24,
    eds_name="epos24.eds",
    velocity_mode=int(obj.OperationMode.VELOCITY),
    velocity_setpoint=obj.VELOCITY_MODE_SETTING,
    knee_encoder=obj.OUTPUT_ENCODER_OBJECT,
    current_in_per_mille=False,
    mode_values=frozenset(int(mode) for mode in obj.OperationMode),
    velocity_quantised_per_ms=True,
)

CIA402 = DriveProfile(
    kind=DriveKind.CIA402,
    eds_name="cia402.eds",
    velocity_mode=CYCLIC_SYNCHRONOUS_VELOCITY,
    velocity_setpoint=obj.TARGET_VELOCITY,
    knee_encoder=ADDITIONAL_POSITION_ACTUAL,
    current_in_per_mille=True,
    # CiA 402-2 modes: profile position 1, velocity 2, profile velocity 3, profile torque 4, homing 6,
    # interpolated position 7, cyclic synchronous position / velocity / torque 8 / 9 / 10.
    mode_values=frozenset((1, 3, 4, 6, 7, 8, 9, 10)),
    velocity_quantised_per_ms=False,
)

_PROFILES = {profile.kind: profile for profile in (EPOS24, CIA402)}


def drive_profile(kind: DriveKind) -> DriveProfile:
    return _PROFILES[kind]
