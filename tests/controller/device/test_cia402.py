from __future__ import annotations

import pytest

from controller.device.cia402 import (
    Command,
    DriveState,
    apply_command,
    command_towards,
    decode_statusword,
    statusword_bits,
)

S = DriveState


@pytest.mark.parametrize("state", list(DriveState))
def test_statusword_round_trip(state: DriveState) -> None:
    assert decode_statusword(statusword_bits(state)) is state
    # Bits outside the state pattern (remote, target reached, warning) do not change the state.
    assert decode_statusword(statusword_bits(state) | 0x0680) is state


@pytest.mark.parametrize(
    ("state", "command", "expected"),
    [
        (S.SWITCH_ON_DISABLED, Command.SHUTDOWN, S.READY_TO_SWITCH_ON),  # 2
        (S.READY_TO_SWITCH_ON, Command.SWITCH_ON, S.SWITCHED_ON),  # 3
        (S.SWITCHED_ON, Command.ENABLE_OPERATION, S.OPERATION_ENABLED),  # 4
        (S.OPERATION_ENABLED, Command.DISABLE_OPERATION, S.SWITCHED_ON),  # 5
        (S.SWITCHED_ON, Command.SHUTDOWN, S.READY_TO_SWITCH_ON),  # 6
        (S.READY_TO_SWITCH_ON, Command.DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),  # 7
        (S.OPERATION_ENABLED, Command.SHUTDOWN, S.READY_TO_SWITCH_ON),  # 8
        (S.OPERATION_ENABLED, Command.DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),  # 9
        (S.SWITCHED_ON, Command.DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),  # 10
        (S.OPERATION_ENABLED, Command.QUICK_STOP, S.QUICK_STOP_ACTIVE),  # 11
        (S.QUICK_STOP_ACTIVE, Command.DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),  # 12
        (S.QUICK_STOP_ACTIVE, Command.ENABLE_OPERATION, S.OPERATION_ENABLED),  # 16
        (S.READY_TO_SWITCH_ON, Command.QUICK_STOP, S.SWITCH_ON_DISABLED),
        (S.SWITCH_ON_DISABLED, Command.ENABLE_OPERATION, S.SWITCH_ON_DISABLED),  # no shortcut
        (S.FAULT, Command.ENABLE_OPERATION, S.FAULT),
        (S.FAULT_REACTION_ACTIVE, Command.FAULT_RESET, S.FAULT_REACTION_ACTIVE),
    ],
)
def test_transitions(state: DriveState, command: Command, expected: DriveState) -> None:
    assert apply_command(state, int(command), 0) is expected


def test_fault_reset_needs_a_rising_edge() -> None:
    assert apply_command(S.FAULT, 0x80, 0x00) is S.SWITCH_ON_DISABLED
    assert apply_command(S.FAULT, 0x80, 0x80) is S.FAULT


def test_command_towards_walks_to_operation_enabled() -> None:
    state = S.SWITCH_ON_DISABLED
    path = [state]
    for _ in range(5):
        command = command_towards(state, S.OPERATION_ENABLED)
        if command is None:
            break
        state = apply_command(state, int(command), 0)
        path.append(state)
    assert path == [S.SWITCH_ON_DISABLED, S.READY_TO_SWITCH_ON, S.SWITCHED_ON, S.OPERATION_ENABLED]
    assert command_towards(S.FAULT, S.OPERATION_ENABLED) is None  # a fault needs an explicit reset
