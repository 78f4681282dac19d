"""The backend's authority over the controller: the session it opens there, and the record of every
command it sends.

The controller accepts motion commands only inside a session the backend opened on it
(controller/session_gate.py). A therapy session opens `session-<id>`; the device screen's actions
outside one (enable, reset a fault, calibrate, characterization tests) run in the `device` session,
which a therapy session's start replaces. Every command but the periodic ones (STATUS, HEARTBEAT,
REPLAY), accepted or refused, goes into the audit log (who, which command, its arguments, the answer)
and, during a therapy session, into its record as a `command` event with the arguments and the
controller's answer. The audit log keeps of the arguments only numbers, booleans and the values of
known enumeration fields (`audit_arguments`): never free text (a stop's reason), names or secrets.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from typing import Any

from backend.context import Services, User
from backend.db import Store
from backend.device_link import DeviceLink, LinkReply
from controller.contract.enums import DeviceKind
from controller.contract.messages import CommandKind

#: The controller session of the device screen's actions outside a therapy session.
DEVICE_SESSION = "device"
#: Sent too often to be worth a record: polling, liveness and gap filling.
_UNRECORDED = frozenset({CommandKind.STATUS, CommandKind.HEARTBEAT, CommandKind.REPLAY})


#: Argument fields whose string values are enumerations or ids, kept in the audit log; any other
#: string (free text such as an emergency stop's reason) is left out.
_AUDITED_STRINGS = frozenset(
    {"mode", "kind", "procedure", "gait_timing", "session", "account", "test", "source", "phase"}
    | {"controller"}
)
#: Fields never audited, whatever their value: credentials and keys.
_SECRET = re.compile(r"pass|secret|token|key|credential|csrf|cookie", re.IGNORECASE)
#: Longest refusal reason kept (the controller's own words: the field and its limit).
_REASON_MAX = 200
#: Longest string kept (enumeration values and session names are short).
_AUDIT_STRING_MAX = 64


def audit_arguments(args: Mapping[str, Any]) -> dict[str, Any]:
    """The part of a command's arguments the audit log keeps (see the module docstring)."""
    kept: dict[str, Any] = {}
    for key, value in args.items():
        key = str(key)
        if _SECRET.search(key):
            continue
        if isinstance(value, bool):
            kept[key] = value
        elif isinstance(value, int | float):
            if math.isfinite(value):
                kept[key] = value
        elif isinstance(value, str):
            if key in _AUDITED_STRINGS and len(value) <= _AUDIT_STRING_MAX:
                kept[key] = value
        elif isinstance(value, Mapping):
            nested = audit_arguments(value)
            if nested:
                kept[key] = nested
        elif isinstance(value, list | tuple):
            numbers = [v for v in value if isinstance(v, int | float) and not isinstance(v, bool)]
            if numbers and len(numbers) == len(value) and all(math.isfinite(v) for v in numbers):
                kept[key] = list(numbers)
    return kept


def therapy_session_name(session_id: int) -> str:
    return f"session-{session_id}"


def open_therapy_session(svc: Services) -> int | None:
    """The running or paused session, if any (at most one is open)."""
    row = svc.store.query_one("SELECT id FROM sessions WHERE state IN ('running', 'paused') ORDER BY id DESC")
    return None if row is None else int(row["id"])


def record_command(
    svc: Services,
    user: User | None,
    kind: CommandKind,
    args: Mapping[str, Any] | None,
    reply: LinkReply,
    session_id: int | None = None,
) -> None:
    """One command in the audit log and, during a therapy session, in its record."""
    if kind in _UNRECORDED:
        return
    if session_id is None:
        session_id = open_therapy_session(svc)
    answer = "accepted" if reply.ok else "refused"
    detail = {"command": kind.value, "args": dict(args or {}), "ok": reply.ok, "reason": reply.reason}
    if kind is CommandKind.OPEN_SESSION and reply.ok and reply.data.get("session_bus_log"):
        # Where the controller writes this session's CAN frames (GENU_BUS_LOG_DIR, BLF or ASC).
        detail["bus_log"] = str(reply.data["session_bus_log"])
    with svc.store.write() as db:
        if session_id is not None:
            db.execute(
                "INSERT INTO session_events (session_id, at_unix_s, kind, detail_json, account_id)"
                " VALUES (?, ?, 'command', ?, ?)",
                [session_id, svc.clock(), json.dumps(detail, default=str), user.id if user else None],
            )
        svc.audit(
            db,
            user,
            f"controller.{kind.value}.{answer}",
            "session" if session_id is not None else "device",
            session_id,
            detail={"args": audit_arguments(args or {})}
            | ({} if reply.ok else {"reason": reply.reason[:_REASON_MAX]}),
        )


def _send(
    svc: Services, user: User | None, kind: CommandKind, args: dict[str, Any], session_id: int | None
) -> LinkReply:
    assert svc.link is not None
    reply = svc.link.request(kind, args, timeout_s=svc.settings.controller_timeout_s)
    record_command(svc, user, kind, args, reply, session_id)
    return reply


def open_on_controller(svc: Services, user: User, name: str, session_id: int | None = None) -> LinkReply:
    """OPEN_SESSION `name` for `user`; a device session left open gives way to a therapy session."""
    if svc.link is None:
        return LinkReply(False, "controller not connected")
    args = {"session": name, "account": user.username}
    reply = _send(svc, user, CommandKind.OPEN_SESSION, args, session_id)
    if not reply.ok and name != DEVICE_SESSION and f"session {DEVICE_SESSION} is open" in reply.reason:
        close_on_controller(svc, user, DEVICE_SESSION)
        reply = _send(svc, user, CommandKind.OPEN_SESSION, args, session_id)
    return reply


def close_on_controller(
    svc: Services, user: User | None, name: str, session_id: int | None = None
) -> LinkReply:
    """CLOSE_SESSION `name`: the controller stops the motion and refuses motion commands again."""
    if svc.link is None:
        return LinkReply(False, "controller not connected")
    return _send(svc, user, CommandKind.CLOSE_SESSION, {"session": name}, session_id)


def device_screen_session(svc: Services, user: User) -> LinkReply:
    """The controller session a device-screen action runs in: the therapy session's, else `device`."""
    running = open_therapy_session(svc)
    name = DEVICE_SESSION if running is None else therapy_session_name(running)
    return open_on_controller(svc, user, name, running)


def reported_device(svc: Services) -> DeviceKind | None:
    """What the controller says it drives (the drive's identity, controller/device/identity.py);
    None without a controller or when it does not say."""
    if svc.link is None:
        return None
    reply = svc.link.request(CommandKind.STATUS, None, timeout_s=svc.settings.controller_timeout_s)
    kind = reply.data.get("device_kind") if reply.ok else None
    return DeviceKind(kind) if kind in {k.value for k in DeviceKind} else None


def resumable_session(store: Store, link: DeviceLink | None, timeout_s: float) -> int | None:
    """At start: the open session the controller still has open too (same controller run: a
    restarted controller has none), which a restarted backend resumes; None otherwise."""
    if link is None:
        return None
    row = store.query_one("SELECT id FROM sessions WHERE state IN ('running', 'paused') ORDER BY id DESC")
    if row is None:
        return None
    reply = link.request(CommandKind.STATUS, None, timeout_s=timeout_s)
    session_id = int(row["id"])
    return session_id if reply.ok and reply.data.get("session") == therapy_session_name(session_id) else None
