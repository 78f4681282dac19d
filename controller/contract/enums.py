"""Enumerations shared by the controller, the link, the simulator and the backend."""

from __future__ import annotations

from collections.abc import Mapping
from enum import StrEnum
from types import MappingProxyType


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


class DriveState(StrEnum):
    """The drive's CiA 402 state, as STATUS `drive_state` reports it (decoded in
    controller/device/cia402.py)."""

    NOT_READY_TO_SWITCH_ON = "not_ready_to_switch_on"
    SWITCH_ON_DISABLED = "switch_on_disabled"
    READY_TO_SWITCH_ON = "ready_to_switch_on"
    SWITCHED_ON = "switched_on"
    OPERATION_ENABLED = "operation_enabled"
    QUICK_STOP_ACTIVE = "quick_stop_active"
    FAULT_REACTION_ACTIVE = "fault_reaction_active"
    FAULT = "fault"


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


class GaitTiming(StrEnum):
    """Who sets the pace of a variable-impedance session (SET_MODE's `gait_timing`)."""

    TRAJECTORY = "trajectory"  # the patient follows the reference timing (CEP 2015 sec. 5.2)
    ONLINE = "online"  # the patient sets the pace; progress estimated from the knee


#: The one mode whose gait progress may come from the knee (GaitTiming.ONLINE): only its spring waits
#: for the estimate to lock on. The backend and the controller both refuse online timing otherwise.
ONLINE_TIMING_MODE = ControlMode.VARIABLE_IMPEDANCE


class SimFault(StrEnum):
    """Faults a test or a trainee can inject into the simulated drive."""

    DROP_FRAMES = "drop_frames"  # value: probability each frame (both directions) is lost
    DELAY_FRAMES = "delay_frames"  # value: delay of every frame the drive sends, s
    BUS_SILENCE = "bus_silence"  # the drive neither sends nor receives
    MOTOR_ENCODER_FROZEN = "motor_encoder_frozen"
    MOTOR_ENCODER_JUMPING = "motor_encoder_jumping"  # value: largest jump, counts (random per reading)
    OUTPUT_ENCODER_FROZEN = "output_encoder_frozen"
    OUTPUT_ENCODER_JUMPING = "output_encoder_jumping"  # value: largest jump, counts (random per reading)
    OVER_CURRENT = "over_current"
    FOLLOWING_ERROR = "following_error"
    SPRING_BREAK = "spring_break"
    CAN_OVERRUN = "can_overrun"


class CharacterizationTest(StrEnum):
    TORQUE_BANDWIDTH = "torque_bandwidth"  # CEP 2015 Fig. 14, knee clamped
    DAMPING = "damping"  # CEP 2015 Fig. 16, T_b against an imposed oscillation
    STIFFNESS = "stiffness"  # CEP 2015 Table 5, T_k against an imposed oscillation
    MOTOR_IMPEDANCE = "motor_impedance"  # Kong 2009 Table III, tau_d = 0 against imposed velocities


class TestState(StrEnum):
    __test__ = False  # not a pytest class

    IDLE = "idle"
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"


class KneeFixtureName(StrEnum):
    """The knee fixture a calibration or a test waits for (STATUS `fixture`)."""

    HELD = "held"  # clamped still
    FREE = "free"  # nothing holds it
    IMPOSED_MOTION = "imposed_motion"  # moved along the motion STATUS names


#: The simulated patient that provides a fixture: clamped = held, free = a relaxed leg. An imposed
#: motion is no behaviour: the simulator imposes the motion itself.
FIXTURE_PATIENT: Mapping[KneeFixtureName, PatientBehaviour] = MappingProxyType(
    {KneeFixtureName.HELD: PatientBehaviour.HELD, KneeFixtureName.FREE: PatientBehaviour.COMPLIANT}
)


def fixture_patient(name: str) -> PatientBehaviour | None:
    """The simulated patient that provides the fixture named `name` (STATUS), None if no behaviour does."""
    try:
        return FIXTURE_PATIENT.get(KneeFixtureName(name))
    except ValueError:
        return None


class AssessmentKind(StrEnum):
    """A knee assessment of the seated patient (controller/assess/)."""

    RANGE_OF_MOTION = "range_of_motion"
    PASSIVE_STIFFNESS = "passive_stiffness"
    VELOCITY_RESISTANCE = "velocity_resistance"


class AssistAction(StrEnum):
    """What an ASSIST command asks of assist-as-needed (controller/assist/)."""

    START = "start"
    FREEZE = "freeze"
    RESUME = "resume"
    RESET = "reset"
    STOP = "stop"


class FaultCode(StrEnum):
    """Every fault the supervisor can latch. Its reason and reaction: controller/safety/faults.py."""

    TORQUE_LIMIT = "torque_limit"
    KNEE_OUT_OF_PATIENT_RANGE = "knee_out_of_patient_range"
    KNEE_OUT_OF_DEVICE_RANGE = "knee_out_of_device_range"
    KNEE_VELOCITY_LIMIT = "knee_velocity_limit"
    DEFLECTION_IMPLAUSIBLE = "deflection_implausible"
    SPRING_TORQUE_MISMATCH = "spring_torque_mismatch"
    MOTOR_ENCODER_FROZEN = "motor_encoder_frozen"
    OUTPUT_ENCODER_FROZEN = "output_encoder_frozen"
    MOTOR_ENCODER_JUMP = "motor_encoder_jump"
    OUTPUT_ENCODER_JUMP = "output_encoder_jump"
    LOOP_OVERRUN = "loop_overrun"
    FEEDBACK_STALE = "feedback_stale"
    DRIVE_HEARTBEAT_LOST = "drive_heartbeat_lost"
    DRIVE_EMCY = "drive_emcy"
    DRIVE_NOT_VERIFIED = "drive_not_verified"
    CALIBRATION_LOST = "calibration_lost"
    CONSOLE_LOST = "console_lost"
    BACKEND_LOST = "backend_lost"
    NON_FINITE = "non_finite"
    EMERGENCY_STOP = "emergency_stop"
