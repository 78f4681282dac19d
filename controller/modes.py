"""Enumerations shared by the controller, the link and the backend."""

from __future__ import annotations

from enum import StrEnum


class ControlMode(StrEnum):
    """What the outer loop asks of the torque loop."""

    TRANSPARENT = "transparent"  # tau_d = 0: the device follows the leg
    TORQUE_TRACKING = "torque_tracking"  # sine, chirp or step of desired torque
    FIXED_IMPEDANCE = "fixed_impedance"  # constant k_v, b_v about a reference
    VARIABLE_IMPEDANCE = "variable_impedance"  # k_v, b_v per gait phase from a schedule
    POSITION_HOLD = "position_hold"  # stiff impedance about the current angle


class TorqueControllerKind(StrEnum):
    """Torque controller in the inner cascade (output: desired motor velocity)."""

    HINF = "hinf"  # CEP 2015 sec. 4.3 mixed-sensitivity design
    PI = "pi"  # baseline
    DOB = "dob"  # Kong 2009: PD + feedforward + disturbance observer


class DriveKind(StrEnum):
    """Which drive is on the bus (GENU_DRIVE): controller/device/drive_profile.py."""

    EPOS24 = "epos24"  # maxon EPOS 24/5 (first generation), velocity mode -2
    CIA402 = "cia402"  # any CiA 402 drive: cyclic synchronous velocity, standard objects


class DeviceKind(StrEnum):
    SIMULATED = "simulated"
    REAL = "real"


class PatientBehaviour(StrEnum):
    """Simulated patient behaviours (trainee mode and tests)."""

    HELD = "held"
    COMPLIANT = "compliant"
    RESISTING = "resisting"
    WALKER = "walker"
    SPASTIC = "spastic"
    FATIGUING = "fatiguing"


class GaitPhase(StrEnum):
    """The seven phases of the gait cycle (Perry 1992); the first four are stance, the last three swing."""

    LOADING_RESPONSE = "loading_response"
    MID_STANCE = "mid_stance"
    TERMINAL_STANCE = "terminal_stance"
    PRE_SWING = "pre_swing"
    INITIAL_SWING = "initial_swing"
    MID_SWING = "mid_swing"
    TERMINAL_SWING = "terminal_swing"
