"""The CiA 402 drive state machine: states, statusword patterns, controlword commands.

Both sides use it: the simulated EPOS applies `apply_command` to its state, the master decodes the
statusword with `decode_statusword` and picks the next command with `command_towards`.
"""

from __future__ import annotations

from enum import IntEnum

# The states are the wire contract's (STATUS drive_state); this module is their state machine.
from controller.contract.enums import DriveState as DriveState

#: The drive's fault states: it runs its fault reaction, then stays in FAULT until a fault reset.
FAULT_STATES: frozenset[DriveState] = frozenset({DriveState.FAULT, DriveState.FAULT_REACTION_ACTIVE})


class StatusBit(IntEnum):
    READY_TO_SWITCH_ON = 1 << 0
    SWITCHED_ON = 1 << 1
    OPERATION_ENABLED = 1 << 2
    FAULT = 1 << 3
    VOLTAGE_ENABLED = 1 << 4
    QUICK_STOP = 1 << 5  # 0 = quick stop active
    SWITCH_ON_DISABLED = 1 << 6
    WARNING = 1 << 7
    REMOTE = 1 << 9
    TARGET_REACHED = 1 << 10
    INTERNAL_LIMIT_ACTIVE = 1 << 11


class Command(IntEnum):
    """Controlword values of the device control commands (CiA 402 table, EPOS Firmware Specification)."""

    SHUTDOWN = 0x0006
    SWITCH_ON = 0x0007
    ENABLE_OPERATION = 0x000F
    DISABLE_VOLTAGE = 0x0000
    QUICK_STOP = 0x0002
    DISABLE_OPERATION = 0x0007
    FAULT_RESET = 0x0080


#: (mask, value) of the statusword for each state (CiA 402).
_PATTERNS: tuple[tuple[int, int, DriveState], ...] = (
    (0x4F, 0x00, DriveState.NOT_READY_TO_SWITCH_ON),
    (0x4F, 0x40, DriveState.SWITCH_ON_DISABLED),
    (0x6F, 0x21, DriveState.READY_TO_SWITCH_ON),
    (0x6F, 0x23, DriveState.SWITCHED_ON),
    (0x6F, 0x27, DriveState.OPERATION_ENABLED),
    (0x6F, 0x07, DriveState.QUICK_STOP_ACTIVE),
    (0x4F, 0x0F, DriveState.FAULT_REACTION_ACTIVE),
    (0x4F, 0x08, DriveState.FAULT),
)

_STATE_BITS: dict[DriveState, int] = {
    DriveState.NOT_READY_TO_SWITCH_ON: 0x00,
    DriveState.SWITCH_ON_DISABLED: 0x40,
    DriveState.READY_TO_SWITCH_ON: 0x21,
    DriveState.SWITCHED_ON: 0x23 | StatusBit.VOLTAGE_ENABLED,
    DriveState.OPERATION_ENABLED: 0x27 | StatusBit.VOLTAGE_ENABLED,
    DriveState.QUICK_STOP_ACTIVE: 0x07 | StatusBit.VOLTAGE_ENABLED,
    DriveState.FAULT_REACTION_ACTIVE: 0x0F | StatusBit.VOLTAGE_ENABLED,
    DriveState.FAULT: 0x08,
}

#: States in which the power stage drives the motor.
POWERED_STATES = frozenset(
    {DriveState.OPERATION_ENABLED, DriveState.QUICK_STOP_ACTIVE, DriveState.FAULT_REACTION_ACTIVE}
)


def decode_statusword(statusword: int) -> DriveState:
    """The CiA 402 state a statusword reports."""
    for mask, value, state in _PATTERNS:
        if statusword & mask == value:
            return state
    # Patterns cover every combination of bits 0-3, 5, 6 the standard allows; others mean a broken drive.
    return DriveState.NOT_READY_TO_SWITCH_ON


def statusword_bits(state: DriveState) -> int:
    """The state bits (0-6) a drive in `state` reports."""
    return int(_STATE_BITS[state])


def apply_command(state: DriveState, controlword: int, previous_controlword: int) -> DriveState:
    """The state after the drive receives `controlword` in `state` (CiA 402 transitions 2-16).

    Fault reset acts on the rising edge of bit 7. Quick stop active leaves to operation enabled on
    enable operation (transition 16) and otherwise stays until its ramp ends (the drive does that).
    """
    if state is DriveState.FAULT:
        rising_reset = controlword & 0x80 and not previous_controlword & 0x80
        return DriveState.SWITCH_ON_DISABLED if rising_reset else state
    if state in (DriveState.NOT_READY_TO_SWITCH_ON, DriveState.FAULT_REACTION_ACTIVE):
        return state
    if controlword & 0x80:
        return state
    if state is DriveState.QUICK_STOP_ACTIVE:
        if controlword & 0x02 == 0:
            return DriveState.SWITCH_ON_DISABLED
        if controlword & 0x0F == 0x0F:
            return DriveState.OPERATION_ENABLED
        return state
    if controlword & 0x02 == 0:  # disable voltage
        return DriveState.SWITCH_ON_DISABLED
    if controlword & 0x06 == 0x02:  # quick stop
        return (
            DriveState.QUICK_STOP_ACTIVE
            if state is DriveState.OPERATION_ENABLED
            else (DriveState.SWITCH_ON_DISABLED)
        )
    if controlword & 0x07 == 0x06:  # shutdown
        return DriveState.READY_TO_SWITCH_ON
    if controlword & 0x0F == 0x07:  # switch on / disable operation
        if state in (DriveState.READY_TO_SWITCH_ON, DriveState.OPERATION_ENABLED, DriveState.SWITCHED_ON):
            return DriveState.SWITCHED_ON
        return state
    if controlword & 0x0F == 0x0F:  # enable operation (the EPOS also takes it from ready to switch on)
        if state in (DriveState.SWITCHED_ON, DriveState.READY_TO_SWITCH_ON, DriveState.OPERATION_ENABLED):
            return DriveState.OPERATION_ENABLED
        return state
    return state


def command_towards(current: DriveState, target: DriveState) -> Command | None:
    """The next controlword on the way from `current` to `target`, or None when there (or waiting).

    Targets that make sense: SWITCH_ON_DISABLED, READY_TO_SWITCH_ON, SWITCHED_ON, OPERATION_ENABLED,
    QUICK_STOP_ACTIVE. A fault is never reset here: that needs an explicit `Command.FAULT_RESET`.
    """
    if current is target:
        return None
    if current in (DriveState.FAULT, DriveState.FAULT_REACTION_ACTIVE, DriveState.NOT_READY_TO_SWITCH_ON):
        return None
    if target is DriveState.SWITCH_ON_DISABLED:
        return Command.DISABLE_VOLTAGE
    if target is DriveState.QUICK_STOP_ACTIVE:
        if current is DriveState.OPERATION_ENABLED:
            return Command.QUICK_STOP
        return None
    if current is DriveState.QUICK_STOP_ACTIVE:
        return Command.ENABLE_OPERATION if target is DriveState.OPERATION_ENABLED else Command.DISABLE_VOLTAGE
    if current is DriveState.SWITCH_ON_DISABLED:
        return Command.SHUTDOWN
    if target is DriveState.READY_TO_SWITCH_ON:
        return Command.SHUTDOWN
    if target is DriveState.SWITCHED_ON:
        return Command.SWITCH_ON
    if target is DriveState.OPERATION_ENABLED:
        return Command.SWITCH_ON if current is DriveState.READY_TO_SWITCH_ON else Command.ENABLE_OPERATION
    return None
