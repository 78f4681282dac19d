"""Object indices, units and error codes of the Maxon EPOS 24/5 as Genu uses them.

The object dictionary itself is epos24.eds (its header says what was chosen and why); this module
names the objects so that the simulated node and the master agree on one spelling.
"""

from __future__ import annotations

from enum import IntEnum
from importlib import resources
from pathlib import Path

from controller.contract.orthosis import ORTHOSIS

#: (index, subindex) of an object in the dictionary.
ObjectAddress = tuple[int, int]

CONTROLWORD: ObjectAddress = (0x6040, 0)
STATUSWORD: ObjectAddress = (0x6041, 0)
MODES_OF_OPERATION: ObjectAddress = (0x6060, 0)
MODES_OF_OPERATION_DISPLAY: ObjectAddress = (0x6061, 0)
POSITION_ACTUAL: ObjectAddress = (0x6064, 0)
MAX_FOLLOWING_ERROR: ObjectAddress = (0x6065, 0)
VELOCITY_DEMAND: ObjectAddress = (0x606B, 0)
VELOCITY_ACTUAL: ObjectAddress = (0x606C, 0)
CURRENT_ACTUAL: ObjectAddress = (0x6078, 0)
MAX_PROFILE_VELOCITY: ObjectAddress = (0x607F, 0)
PROFILE_ACCELERATION: ObjectAddress = (0x6083, 0)
PROFILE_DECELERATION: ObjectAddress = (0x6084, 0)
QUICK_STOP_DECELERATION: ObjectAddress = (0x6085, 0)
QUICK_STOP_OPTION_CODE: ObjectAddress = (0x605A, 0)
ABORT_CONNECTION_OPTION_CODE: ObjectAddress = (0x6007, 0)
TARGET_VELOCITY: ObjectAddress = (0x60FF, 0)
CONTINUOUS_CURRENT_LIMIT: ObjectAddress = (0x6410, 1)
OUTPUT_CURRENT_LIMIT: ObjectAddress = (0x6410, 2)
MAX_SPEED_CURRENT_MODE: ObjectAddress = (0x6410, 4)
VELOCITY_MODE_SETTING: ObjectAddress = (0x206B, 0)
CURRENT_ACTUAL_AVERAGED: ObjectAddress = (0x2027, 0)
VELOCITY_ACTUAL_AVERAGED: ObjectAddress = (0x2028, 0)
#: The knee (output) encoder, HEDS 5540, counted by the EPOS on its digital position input
#: ("Digital Position Input", digital position setting value). docs/epos24.md says what is unverified.
OUTPUT_ENCODER_OBJECT: ObjectAddress = (0x2300, 1)
DIGITAL_POSITION_SCALING_NUMERATOR: ObjectAddress = (0x2300, 2)
DIGITAL_POSITION_SCALING_DENOMINATOR: ObjectAddress = (0x2300, 3)
#: The motor encoder's own counter on the EPOS ("Incremental Encoder 1 Counter"): not the knee encoder.
INCREMENTAL_ENCODER_1_COUNTER: ObjectAddress = (0x2020, 0)
SOFTWARE_VERSION: ObjectAddress = (0x2003, 1)
HARDWARE_VERSION: ObjectAddress = (0x2003, 2)
MISCELLANEOUS_CONFIGURATION: ObjectAddress = (0x2008, 0)
#: 0x2008 bit 3: the velocity of the main sensor is measured exactly from the encoder pulse time;
#: clear, 0x606C comes from the count difference per ms (1 qc/ms steps).
MISC_MEASURE_MAIN_SPEED_EXACTLY = 0x0008
ENCODER_PULSES_PER_REV: ObjectAddress = (0x2210, 1)
POSITION_SENSOR_TYPE: ObjectAddress = (0x2210, 2)
IDENTITY_VENDOR: ObjectAddress = (0x1018, 1)
IDENTITY_PRODUCT: ObjectAddress = (0x1018, 2)
IDENTITY_REVISION: ObjectAddress = (0x1018, 3)
IDENTITY_SERIAL: ObjectAddress = (0x1018, 4)
ERROR_REGISTER: ObjectAddress = (0x1001, 0)
ERROR_HISTORY_COUNT: ObjectAddress = (0x1003, 0)
SYNC_COB_ID: ObjectAddress = (0x1005, 0)
COMM_CYCLE_PERIOD: ObjectAddress = (0x1006, 0)
EMCY_COB_ID: ObjectAddress = (0x1014, 0)
CONSUMER_HEARTBEAT_1: ObjectAddress = (0x1016, 1)
PRODUCER_HEARTBEAT: ObjectAddress = (0x1017, 0)

RPDO_COMM_BASE = 0x1400
RPDO_MAP_BASE = 0x1600
TPDO_COMM_BASE = 0x1800
TPDO_MAP_BASE = 0x1A00
PDO_COUNT = 4
#: COB-ID bit 31: the PDO is not valid (disabled).
PDO_DISABLED_BIT = 1 << 31
#: Transmission type 1: sent (TPDO) or applied (RPDO) on every SYNC.
TRANSMISSION_EVERY_SYNC = 1
#: Transmission types 254/255: event-driven (manufacturer / device profile); an RPDO acts on receipt.
TRANSMISSION_EVENT_MANUFACTURER = 254
TRANSMISSION_EVENT_PROFILE = 255
#: The EPOS's velocity sampling without 0x2008 bit 3: counts per millisecond.
VELOCITY_SAMPLE_S = 0.001


def velocity_step_rpm(counts_per_rev: int) -> float:
    """The step of 0x606C when the drive derives velocity from counts per ms (1 qc/ms in rpm)."""
    if counts_per_rev <= 0:
        raise ValueError(f"counts_per_rev={counts_per_rev} must be positive")
    return 60.0 / (counts_per_rev * VELOCITY_SAMPLE_S)

#: The orthosis's encoders and gear (controller/contract/orthosis.py).
MOTOR_COUNTS_PER_REV = ORTHOSIS.motor_counts_per_rev
OUTPUT_COUNTS_PER_REV = ORTHOSIS.knee_counts_per_rev
GEAR_RATIO = round(ORTHOSIS.gear_ratio)


class OperationMode(IntEnum):
    """Values of 0x6060 the EPOS accepts (EPOS Firmware Specification; docs/epos24.md)."""

    PROFILE_POSITION = 1
    PROFILE_VELOCITY = 3
    HOMING = 6
    INTERPOLATED_POSITION = 7
    POSITION = -1
    VELOCITY = -2
    CURRENT = -3
    DIAGNOSTIC = -4
    MASTER_ENCODER = -5
    STEP_DIRECTION = -6


class EposErrorCode(IntEnum):
    """EMCY / 0x1003 error codes of the EPOS (EPOS Firmware Specification, error code list)."""

    NO_ERROR = 0x0000
    GENERIC = 0x1000
    OVER_CURRENT = 0x2310
    OVER_VOLTAGE = 0x3210
    UNDER_VOLTAGE = 0x3220
    OVER_TEMPERATURE = 0x4210
    SUPPLY_VOLTAGE_LOW = 0x5113
    INTERNAL_SOFTWARE = 0x6100
    SOFTWARE_PARAMETER = 0x6320
    POSITION_SENSOR = 0x7320
    #: Not in the first-generation list as far as Genu knows it: used for the auxiliary (joint) encoder.
    AUXILIARY_POSITION_SENSOR = 0x7321
    CAN_OVERRUN_OBJECTS_LOST = 0x8110
    CAN_OVERRUN = 0x8111
    CAN_PASSIVE_MODE = 0x8120
    CAN_LIFE_GUARD = 0x8130  # also raised by the heartbeat consumer
    CAN_TRANSMIT_COB_ID_COLLISION = 0x8150
    CAN_BUS_OFF = 0x81FD
    CAN_RX_QUEUE_OVERRUN = 0x81FE
    CAN_TX_QUEUE_OVERRUN = 0x81FF
    CAN_PDO_LENGTH = 0x8210
    FOLLOWING_ERROR = 0x8611
    HALL_SENSOR = 0xFF01
    INDEX_PROCESSING = 0xFF02
    ENCODER_RESOLUTION = 0xFF03
    HALL_SENSOR_NOT_FOUND = 0xFF04
    NEGATIVE_LIMIT = 0xFF06
    POSITIVE_LIMIT = 0xFF07
    HALL_ANGLE_DETECTION = 0xFF08
    SOFTWARE_POSITION_LIMIT = 0xFF09
    POSITION_SENSOR_BREACH = 0xFF0A
    SYSTEM_OVERLOADED = 0xFF0B

    @classmethod
    def decode(cls, code: int) -> EposErrorCode | int:
        """The named code, or the raw integer when the drive sent one Genu does not know."""
        try:
            return cls(code)
        except ValueError:
            return code


class ErrorRegisterBit(IntEnum):
    """Bits of 0x1001 (CiA 301)."""

    GENERIC = 0x01
    CURRENT = 0x02
    VOLTAGE = 0x04
    TEMPERATURE = 0x08
    COMMUNICATION = 0x10
    DEVICE_PROFILE = 0x20
    MANUFACTURER = 0x80


def error_register_bits(code: EposErrorCode) -> int:
    """The 0x1001 bits an error sets (CiA 301: generic always, plus the class of the code)."""
    bits = int(ErrorRegisterBit.GENERIC)
    group = int(code) & 0xF000
    if group == 0x2000:
        bits |= ErrorRegisterBit.CURRENT
    elif group == 0x3000:
        bits |= ErrorRegisterBit.VOLTAGE
    elif group == 0x4000:
        bits |= ErrorRegisterBit.TEMPERATURE
    elif group == 0x8000:
        bits |= ErrorRegisterBit.COMMUNICATION
    elif group in (0x7000, 0xF000):
        bits |= ErrorRegisterBit.MANUFACTURER
    return bits


def eds_path() -> Path:
    """Where epos24.eds is installed beside this module."""
    return Path(str(resources.files("controller.device").joinpath("epos24.eds")))
