"""The controller watch (backend/controller_watch.py) and a restarted backend's resume, in-process
against the fake controller: the watch's own clock is stepped, nothing sleeps."""

from __future__ import annotations

from backend.app import create_app
from backend.context import Role
from backend.controller_watch import ControllerWatch
from controller.link.messages import CommandKind
from tests.backend.conftest import Env, FakeClock, settings_for


def _running(env: Env) -> tuple[object, int]:
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client)
    body = {"patient_id": patient["id"], "mode": "transparent", "device": "simulated"}
    sid = client.post("/api/sessions", json=body).json()["id"]
    assert client.post(f"/api/sessions/{sid}/start").status_code == 200
    env.controller.produce(50)
    env.pump()
    return client, sid


def test_a_silent_controller_that_answers_is_left_alone(env: Env) -> None:
    client, sid = _running(env)
    now = [env.svc.hub.last_arrival_unix_s + 5.0]  # type: ignore[union-attr]
    watch = ControllerWatch(env.svc, wall_clock=lambda: now[0])
    assert watch.check() is None  # STATUS answered: only a busy machine
    assert client.get(f"/api/sessions/{sid}").json()["state"] == "running"  # type: ignore[attr-defined]


def test_a_dead_controller_aborts_the_session_with_reason_and_time_and_needs_a_reset(env: Env) -> None:
    client, sid = _running(env)
    last = env.svc.hub.last_arrival_unix_s  # type: ignore[union-attr]
    now = [last + 0.1]
    watch = ControllerWatch(env.svc, wall_clock=lambda: now[0])
    env.controller.refuse[CommandKind.STATUS] = "no reply from the controller within 0.25 s"
    assert watch.check() is None  # 0.1 s of silence is not yet a loss
    now[0] = last + 0.3
    assert watch.check() == sid
    session = client.get(f"/api/sessions/{sid}").json()  # type: ignore[attr-defined]
    assert session["state"] == "aborted" and session["stopped_at_unix_s"] == now[0]
    assert session["recording_complete"] is False and "controller lost at" in session["incomplete_reason"]
    assert "last sample seq 49" in session["incomplete_reason"] and session["sample_count"] == 50
    events = client.get(f"/api/sessions/{sid}/events").json()  # type: ignore[attr-defined]
    lost = [e["detail"] for e in events if e["kind"] == "fault"]
    assert lost[-1]["code"] == "controller_lost" and lost[-1]["last_seq"] == 49
    status = client.get("/api/device/status").json()  # type: ignore[attr-defined]
    assert status["fault"] == "controller_lost" and "controller lost at" in status["fault_reason"]
    # A new start is refused until the fault is reset on the device screen.
    del env.controller.refuse[CommandKind.STATUS]
    patient = session["patient_id"]
    again = client.post(  # type: ignore[attr-defined]
        "/api/sessions", json={"patient_id": patient, "mode": "transparent", "device": "simulated"}
    ).json()["id"]
    refused = client.post(f"/api/sessions/{again}/start")  # type: ignore[attr-defined]
    assert refused.status_code == 409 and "reset the fault" in refused.text
    assert client.post("/api/device/reset-fault").status_code == 200  # type: ignore[attr-defined]
    assert client.get("/api/device/status").json()["fault"] == ""  # type: ignore[attr-defined]
    assert client.post(f"/api/sessions/{again}/start").status_code == 200  # type: ignore[attr-defined]


def test_a_restarted_backend_resumes_the_session_the_controller_still_has_open(env: Env) -> None:
    _, sid = _running(env)
    env.controller.status["session"] = f"session-{sid}"
    env.controller.produce(30)  # published while no backend ran: only the ring has them
    env.controller.outbox.clear()
    env.svc.store.close()
    app = create_app(settings_for(env.tmp_path), env.controller, clock=FakeClock(), pump=False)
    svc = app.state.services
    try:
        assert svc.recorder.session_id == sid
        env.controller.produce(20)
        svc.hub.pump_once()
        svc.recorder.poll()
        svc.recorder.request_replay()
        svc.recorder.flush()
        row = svc.store.query_one("SELECT * FROM sessions WHERE id = ?", (sid,))
        events = svc.store.query_all("SELECT detail_json FROM session_events WHERE session_id = ?", (sid,))
    finally:
        svc.store.close()
    assert row["state"] == "running"
    assert (row["first_seq"], row["last_seq"], row["sample_count"]) == (0, 99, 100)
    assert any('"backend_restarted"' in e["detail_json"] for e in events)


def test_a_restarted_backend_closes_a_session_the_controller_no_longer_has(env: Env) -> None:
    _, sid = _running(env)
    env.controller.status["session"] = ""  # a restarted controller: no session, no ring of ours
    env.svc.store.close()
    app = create_app(settings_for(env.tmp_path), env.controller, clock=FakeClock(), pump=False)
    svc = app.state.services
    try:
        row = svc.store.query_one("SELECT * FROM sessions WHERE id = ?", (sid,))
    finally:
        svc.store.close()
    assert svc.recorder.session_id is None
    assert row["state"] == "aborted" and "recording interrupted" in row["incomplete_reason"]
