"""The live WebSocket (telemetry, status, heartbeat, estop) and the console served from the same origin."""

from __future__ import annotations

from pathlib import Path

import pytest
from starlette.websockets import WebSocketDisconnect

from backend.app import create_app
from backend.context import Role
from backend.live import decimate
from backend.settings import BackendSettings
from controller.link.messages import CommandKind


def test_live_channel_streams_telemetry_status_and_forwards_heartbeat(env) -> None:
    client = env.client(Role.CLINICIAN)
    env.controller.fault = ""
    env.controller.produce(40)
    env.svc.hub.pump_once()
    with client.websocket_connect("/api/live") as ws:
        seen = {}
        while len(seen) < 2:
            message = ws.receive_json()
            seen[message["type"]] = message
        telemetry = seen["telemetry"]["samples"]
        assert telemetry[-1]["seq"] == 38 and set(telemetry[0]) >= {
            "knee_angle_deg",
            "measured_torque_nm",
            "gait_phase",
            "fault",
        }
        assert seen["status"]["connected"] is True
        ws.send_json({"type": "heartbeat"})
        env.controller.fault = "E_OVERCURRENT"
        env.controller.produce(5)
        env.svc.hub.pump_once()
        fault = None
        for _ in range(50):
            message = ws.receive_json()
            if message["type"] == "fault":
                fault = message
                break
        assert fault is not None and fault["code"] == "E_OVERCURRENT"
        ws.send_json({"type": "estop"})
        for _ in range(200):
            if env.controller.estops:
                break
            ws.receive_json()
    assert CommandKind.HEARTBEAT in env.controller.kinds()
    assert env.controller.estops


def test_live_channel_needs_login_and_same_origin(env) -> None:
    with pytest.raises(WebSocketDisconnect) as closed, env.client().websocket_connect("/api/live") as ws:
        ws.receive_json()
    assert closed.value.code == 4401
    client = env.client(Role.TRAINEE)
    with (
        pytest.raises(WebSocketDisconnect) as closed,
        client.websocket_connect("/api/live", headers={"Origin": "http://evil.example"}) as ws,
    ):
        ws.receive_json()
    assert closed.value.code == 4403


def test_decimation_keeps_at_least_50_hz(env) -> None:
    env.controller.rate_hz = 1000.0
    samples = env.controller.produce(1000)  # one second at 1 kHz
    kept = decimate(samples)
    assert 50 <= len(kept) <= 110


def test_built_console_is_served_with_client_side_routes(tmp_path: Path) -> None:
    dist = tmp_path / "dist"
    (dist / "assets").mkdir(parents=True)
    (dist / "index.html").write_text("<html>console</html>")
    (dist / "assets" / "app.js").write_text("console.log(1)")
    app = create_app(BackendSettings(db_path=tmp_path / "g.sqlite", frontend_dist=dist), pump=False)
    from fastapi.testclient import TestClient

    client = TestClient(app)
    assert client.get("/").text == "<html>console</html>"
    assert client.get("/patients/12/sessions").text == "<html>console</html>"
    assert client.get("/assets/app.js").text == "console.log(1)"
    assert client.get("/api/nothing").status_code == 404
    assert client.get("/../../etc/passwd").text == "<html>console</html>"
    assert "swagger" not in client.get("/docs").text.lower()
    assert client.get("/openapi.json").status_code == 200
    app.state.services.store.close()
