"""Motion commands only inside a session the backend opened on the controller.

The backend opens a session (OPEN_SESSION with the id it records) before it sends anything that can
move the knee or change how it moves; outside one those commands are refused with the reason. The
stops (STOP, DISABLE, ESTOP), STATUS, HEARTBEAT and REPLAY are always accepted: stopping never
needs permission. A controller that starts has no session open, so after a crash of the controller
nothing moves until the backend opens a new one (and a latched fault is reset inside it).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from controller.errors import CommandRejected
from controller.link.messages import CommandKind

#: Commands that move the knee, or change what a moving knee gets.
MOTION_COMMANDS = frozenset(
    {
        CommandKind.SET_LIMITS,
        CommandKind.SET_MODE,
        CommandKind.SET_TORQUE_CONTROLLER,
        CommandKind.SET_IMPEDANCE,
        CommandKind.LOAD_SCHEDULE,
        CommandKind.ENABLE,
        CommandKind.START_TEST,
        CommandKind.ASSESS,
        CommandKind.ASSIST,
        CommandKind.CALIBRATE,
        CommandKind.RESET_FAULT,
    }
)

_SESSION_ID = re.compile(r"^[A-Za-z0-9_.:-]{1,64}$")


@dataclass(frozen=True, slots=True)
class ControllerSession:
    session_id: str
    account: str
    opened_at_unix_s: float


def _text(args: Mapping[str, Any], name: str, pattern: re.Pattern[str] | None = None) -> str:
    value = args.get(name)
    if not isinstance(value, str) or not value or len(value) > 64 or (pattern and not pattern.match(value)):
        raise CommandRejected(
            f"{name}={value!r}: a text of 1 to 64 letters, digits or _.:- is required", field=name
        )
    return value


class SessionGate:
    """The session open on this controller, if any (loop thread only)."""

    def __init__(self) -> None:
        self.current: ControllerSession | None = None

    def require(self, kind: CommandKind, args: Mapping[str, Any]) -> None:
        """Refuse a motion command outside a session (a START_TEST that only reads a result passes)."""
        if kind not in MOTION_COMMANDS or self.current is not None:
            return
        if kind in (CommandKind.START_TEST, CommandKind.ASSESS) and set(args) == {"result"}:
            return
        raise CommandRejected(
            f"{kind.value}: refused, no session is open on the controller (the backend opens one"
            " with open_session)",
            field="session",
        )

    def open(self, args: Mapping[str, Any], now_unix_s: float) -> ControllerSession:
        """OPEN_SESSION {session, account}: the same id again is accepted (a restarted backend)."""
        session_id = _text(args, "session", _SESSION_ID)
        account = _text(args, "account")
        current = self.current
        if current is not None:
            if current.session_id == session_id:
                return current
            raise CommandRejected(
                f"session={session_id}: session {current.session_id} is open; close it first",
                field="session",
            )
        self.current = ControllerSession(session_id, account, now_unix_s)
        return self.current

    def close(self, args: Mapping[str, Any]) -> ControllerSession:
        """CLOSE_SESSION {session}: only the session that is open."""
        session_id = _text(args, "session", _SESSION_ID)
        current = self.current
        if current is None or current.session_id != session_id:
            open_one = current.session_id if current else "none"
            raise CommandRejected(f"session={session_id}: not open (open: {open_one})", field="session")
        self.current = None
        return current

    def status(self) -> dict[str, Any]:
        current = self.current
        if current is None:
            return {"session": "", "session_account": ""}
        return {"session": current.session_id, "session_account": current.account}
