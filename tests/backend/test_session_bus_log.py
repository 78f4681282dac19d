"""The session's record names the controller's CAN log of that session (controller/device/bus_log.py),
so the engineer finds it from the session's export."""

from __future__ import annotations

from backend.context import Role
from tests.backend.test_sessions_recorder import start_session


def test_the_session_export_names_the_bus_log_the_controller_opened(env) -> None:  # type: ignore[no-untyped-def]
    path = "/var/lib/genu/can/can-session-session-1-20261223T180000Z.blf"
    env.controller.status["session_bus_log"] = path
    client = env.client(Role.CLINICIAN)
    _, sid = start_session(env, client)
    exported = client.get(f"/api/sessions/{sid}/export/json").json()
    opened = [e["detail"] for e in exported["events"] if e["detail"].get("command") == "open_session"]
    assert opened and opened[0]["bus_log"] == path


def test_no_bus_log_named_when_the_controller_keeps_none(env) -> None:  # type: ignore[no-untyped-def]
    client = env.client(Role.CLINICIAN)
    _, sid = start_session(env, client)
    exported = client.get(f"/api/sessions/{sid}/export/json").json()
    opened = [e["detail"] for e in exported["events"] if e["detail"].get("command") == "open_session"]
    assert opened and "bus_log" not in opened[0]
