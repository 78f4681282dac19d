"""The drive's units and SI: the one place where counts, rpm and mA become rad, rad/s and A, and the
control chain's motor velocity set-point in rad/s becomes the drive's rpm.

The EPOS master (either drive profile) and the lockstep path hand the control chain a
`DriveMeasurement` built here from the raw TPDO set (`DriveFeedback`), with the encoder resolutions
taken from the one description of the orthosis (controller/contract/orthosis.py). Both profiles report
0x606C in rpm at the motor shaft and the master gives the current in mA whatever the drive counts
it in (drive_profile.py), so one conversion serves both. Both take the set-point (0x206B, 0x60FF) in
whole rpm at the motor shaft: the runtime and the lockstep rig send `setpoint_rpm` rounded.

The angles are the encoders' own: zero where each encoder was at power-up. Where the spring is
unloaded (the calibration's offsets) is the sensing's business (controller/control/sensing.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from mypy_extensions import mypyc_attr

from controller.contract.orthosis import ORTHOSIS, OrthosisDescription
from controller.records import builder

if TYPE_CHECKING:  # the raw set only types the conversion: no import of device/ at run time
    from controller.device.drive_io import DriveFeedback

_TWO_PI = 2.0 * math.pi
RAD_PER_S_PER_RPM = _TWO_PI / 60.0
RPM_PER_RAD_PER_S = 60.0 / _TWO_PI


# A Python class even when compiled: built every tick by records.builder (faster than a native one).
@mypyc_attr(native_class=False)
@dataclass(frozen=True, slots=True)
class DriveMeasurement:
    """One TPDO set in SI units: what the control chain sees of the drive."""

    timestamp_s: float  # when the controller received the set (controller clock)
    fresh: bool  # False when the set did not answer the last SYNC
    statusword: int  # 0x6041, decoded by the CiA 402 state machine (controller/device/cia402.py)
    motor_angle_rad: float  # theta_m, motor shaft, from the motor encoder (0x6064)
    knee_angle_rad: float  # theta_l, knee (output) encoder
    motor_velocity_rad_per_s: float  # 0x606C, motor shaft
    current_a: float  # 0x6078, motor current


_make_measurement = builder(DriveMeasurement)


class DriveUnits:
    """Counts, rpm and mA of one orthosis's drive to SI, and the set-point from rad/s to rpm."""

    __slots__ = ("_knee_scale", "_motor_scale", "orthosis")

    def __init__(self, orthosis: OrthosisDescription = ORTHOSIS) -> None:
        self.orthosis = orthosis
        self._motor_scale = orthosis.motor_counts_per_rev
        self._knee_scale = orthosis.knee_counts_per_rev

    def motor_angle_rad(self, counts: int) -> float:
        return _TWO_PI * counts / self._motor_scale

    def knee_angle_rad(self, counts: int) -> float:
        return _TWO_PI * counts / self._knee_scale

    def setpoint_rpm(self, velocity_rad_per_s: float) -> float:
        """A motor velocity set-point in the drive's rpm, before its rounding to a whole rpm (what
        telemetry records as motor_velocity_command_rpm); the drive is sent `round()` of it."""
        return velocity_rad_per_s * RPM_PER_RAD_PER_S

    def measurement(self, feedback: DriveFeedback) -> DriveMeasurement:
        """The SI view of one raw set (every tick: plain arithmetic, the record built by `builder`)."""
        return _make_measurement(
            feedback.timestamp_s,
            feedback.fresh,
            feedback.statusword,
            _TWO_PI * feedback.motor_position_counts / self._motor_scale,
            _TWO_PI * feedback.output_position_counts / self._knee_scale,
            feedback.motor_velocity_rpm * RAD_PER_S_PER_RPM,
            feedback.current_ma / 1000.0,
        )


#: The units of the orthosis of CEP 2015.
UNITS = DriveUnits()
