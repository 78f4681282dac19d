"""States of the supervisor, what they ask of the drive, and the safe state chosen per exercise."""

from __future__ import annotations

from enum import IntFlag, StrEnum

from controller.modes import ControlMode


class SafetyState(StrEnum):
    INHIBITED = "inhibited"  # drive not verified or calibration missing: nothing may move
    READY = "ready"  # allowed to be enabled; power stage off
    RAMPING_UP = "ramping_up"  # enabled, torque scale rising over at least 1 s
    ACTIVE = "active"  # full allowed torque
    STOPPING = "stopping"  # protective stop (or clinician stop): torque scale falling to zero
    STOPPED_FAULT = "stopped_fault"  # protective stop done; latched until reset + enable
    QUICK_STOP = "quick_stop"  # drive told to quick stop; latched until reset + enable


#: States in which the torque loop runs and the allowed torque may be non-zero.
MOVING_STATES = frozenset({SafetyState.RAMPING_UP, SafetyState.ACTIVE, SafetyState.STOPPING})


class SafeState(StrEnum):
    """Where a protective stop ends once the torque has ramped to zero."""

    HOLD = "hold"  # the worm wheel is held still (velocity set-point 0); the knee rests on the spring
    FREE = "free"  # the torque loop keeps regulating zero interaction torque: the leg moves freely


class DriveAction(StrEnum):
    """What the caller must make the drive do this tick (mapped to CiA 402 controlword by the master)."""

    DISABLED = "disabled"  # power stage off (switched on / ready to switch on)
    RUN = "run"  # operation enabled, send the allowed motor velocity command
    HOLD = "hold"  # operation enabled, velocity set-point 0
    QUICK_STOP = "quick_stop"  # controlword quick stop


#: Safe state after a protective stop, per exercise. Walking exercises end FREE: holding the knee
#: mid-stride could make the patient stumble, and the torque loop still runs because only faults
#: that leave the sensors trustworthy lead to a protective stop. Exercises with the leg at rest
#: (torque tests, position hold) end HOLD, so the device stays where it was when the torque reached
#: zero. Fixed impedance (seated resistive training) ends FREE so that the patient is not held
#: against a spring at the end of a push.
SAFE_STATE_BY_MODE: dict[ControlMode, SafeState] = {
    ControlMode.TRANSPARENT: SafeState.FREE,
    ControlMode.VARIABLE_IMPEDANCE: SafeState.FREE,
    ControlMode.FIXED_IMPEDANCE: SafeState.FREE,
    ControlMode.TORQUE_TRACKING: SafeState.HOLD,
    ControlMode.POSITION_HOLD: SafeState.HOLD,
}


class LimitFlag(IntFlag):
    """Limits active in a tick, sent in telemetry as `limit_flags`."""

    NONE = 0
    TORQUE = 1  # desired torque clipped to the torque limit
    KNEE_MIN = 2  # outward (extending) torque reduced near or at the lower knee limit
    KNEE_MAX = 4  # outward (flexing) torque reduced near or at the upper knee limit
    MOTOR_VELOCITY = 8  # motor velocity command clipped
    RAMP = 16  # torque scaled by an enable or stop ramp
    MOTION_INHIBITED = 32  # torque forced to zero in this state (velocity too, unless the safe state is FREE)
    NON_FINITE = 64  # a non-finite command was replaced by zero
