"""Sessions end to end against the in-process controller stand-in, and the recorder's gap handling."""

from __future__ import annotations

import json
import sqlite3

from backend.context import Role
from backend.recorder import Recorder, recover_interrupted
from backend.sample_store import read_table, to_samples
from controller.link.messages import CommandKind, TelemetrySample


def start_session(env, client, *, mode="variable_impedance"):
    patient = env.create_patient(client)
    version = client.post(
        f"/api/patients/{patient['id']}/schedules", json={"name": "gait", "phases": env.phases()}
    ).json()["latest"]["id"]
    session = client.post(
        "/api/sessions",
        json={
            "patient_id": patient["id"],
            "schedule_version_id": version,
            "mode": mode,
            "device": "simulated",
            "device_serial": "SIM-1",
        },
    ).json()
    started = client.post(f"/api/sessions/{session['id']}/start")
    assert started.status_code == 200, started.text
    return patient, session["id"]


def stored(env, session_id: int) -> list[int]:
    conn = env.svc.store.reader()
    try:
        return read_table(conn, session_id).column("seq").to_pylist()
    finally:
        conn.close()


def test_session_lifecycle_records_every_sample_and_events(env) -> None:
    client = env.client(Role.CLINICIAN)
    patient, sid = start_session(env, client)
    # STATUS: which device the controller drives and its configured limits (asked when the patient
    # was saved); then the session opened on the controller, then its settings.
    sent = [(k, a) for k, a in env.controller.commands if k is not CommandKind.STATUS]
    kinds = [k for k, _ in sent]
    assert kinds[0] is CommandKind.OPEN_SESSION
    assert sent[0][1] == {"session": f"session-{sid}", "account": "clinician"}
    kinds = kinds[1:]
    assert (
        kinds[:4]
        == [
            CommandKind.SET_LIMITS,
            CommandKind.SET_TORQUE_CONTROLLER,
            CommandKind.LOAD_SCHEDULE,
            CommandKind.SET_MODE,
        ]
        and kinds[-1] is CommandKind.ENABLE
    )
    limits = next(args for kind, args in sent if kind is CommandKind.SET_LIMITS)
    assert limits is not None
    assert abs(limits["torque_limit_nm"] - 8.0) < 1e-12 and limits["knee_max_rad"] > 1.1
    loaded = next(args for kind, args in sent if kind is CommandKind.LOAD_SCHEDULE)
    assert loaded is not None
    assert [p["stiffness_nm_per_rad"] for p in loaded["schedule"]["phases"]] == [100, 25]
    assert next(args for kind, args in sent if kind is CommandKind.SET_TORQUE_CONTROLLER) == {"kind": "hinf"}

    env.controller.produce(450)
    env.pump()
    assert client.post(f"/api/sessions/{sid}/pause").json()["state"] == "paused"
    env.controller.produce(50)
    env.pump()
    assert client.post(f"/api/sessions/{sid}/start").json()["state"] == "running"
    change = client.post(
        f"/api/sessions/{sid}/impedance", json={"stiffness_nm_per_rad": 40, "damping_nm_s_per_rad": 2}
    )
    assert change.status_code == 200
    too_stiff = client.post(
        f"/api/sessions/{sid}/impedance", json={"stiffness_nm_per_rad": 400, "damping_nm_s_per_rad": 2}
    )
    assert too_stiff.status_code == 422 and "150" in too_stiff.text
    client.post(f"/api/sessions/{sid}/events", json={"text": "patient reports fatigue"})
    env.controller.produce(500)
    env.pump()
    stopped = client.post(f"/api/sessions/{sid}/stop").json()
    assert stopped["state"] == "stopped" and stopped["recording_complete"] is True
    assert stopped["sample_count"] == 1000 and (stopped["first_seq"], stopped["last_seq"]) == (0, 999)
    assert stored(env, sid) == list(range(1000))
    events = [e["kind"] for e in client.get(f"/api/sessions/{sid}/events").json()]
    # The commands sent to the controller are in the record too (backend/controller_session.py).
    therapy = [e for e in events if e != "command"]
    assert therapy == ["start", "pause", "resume", "schedule_change", "note", "stop"]
    assert events.count("command") >= 10

    metrics = client.get(f"/api/sessions/{sid}/metrics").json()
    assert abs(metrics["duration_s"] - 999 / 200) < 1e-9
    assert metrics["gait_cycles"] == 2  # 5 s of a 2.2 s gait cycle
    assert 0.0 < metrics["rms_torque_error_nm"] < 0.1  # the stand-in's error is 0.1 sin(7 t)
    assert 30 < metrics["knee_rom_deg"] < 35  # 0.6 rad peak-to-peak
    assert metrics["overruns"] == 2 and metrics["loop_jitter_us"] > 0
    chart = client.get(f"/api/sessions/{sid}/samples", params={"max_points": 100}).json()
    assert chart["stride"] == 10 and len(chart["samples"]) == 100 and chart["samples"][1]["seq"] == 10
    progress = client.get(f"/api/patients/{patient['id']}/progress").json()["sessions"]
    assert progress[0]["session_id"] == sid and progress[0]["knee_rom_deg"] == metrics["knee_rom_deg"]


def test_lost_samples_are_replayed_from_the_ring(env) -> None:
    client = env.client(Role.CLINICIAN)
    _, sid = start_session(env, client)
    env.controller.produce(300, drop=range(100, 140))
    env.pump()
    recorder = env.svc.recorder
    assert recorder.missing_ranges() == ()  # poll() asked for the replay right away
    assert CommandKind.REPLAY in env.controller.kinds()
    assert stored(env, sid) == list(range(300))
    replay = next(a for k, a in env.controller.commands if k is CommandKind.REPLAY)
    assert (replay["from_seq"], replay["to_seq"]) == (100, 139)
    assert client.post(f"/api/sessions/{sid}/stop").json()["recording_complete"] is True


def test_replayed_samples_arriving_on_the_stream_fill_the_gap(env) -> None:
    client = env.client(Role.CLINICIAN)
    _, sid = start_session(env, client)
    env.controller.replay_enabled = False
    made = env.controller.produce(200, drop={50, 51, 52})
    env.pump()
    assert env.svc.recorder.missing_ranges() == ((50, 52),)
    env.svc.recorder.ingest([made[51], made[50], made[52], made[10]])  # out of order and a duplicate
    env.svc.recorder.flush()
    assert env.svc.recorder.missing_ranges() == ()
    assert stored(env, sid) == list(range(200))


def test_unrecoverable_gap_marks_the_session_incomplete_with_its_last_sample(env) -> None:
    client = env.client(Role.CLINICIAN)
    _, sid = start_session(env, client)
    env.controller.replay_enabled = False
    env.controller.produce(250, drop=range(10, 20))
    env.pump()
    stopped = client.post(f"/api/sessions/{sid}/stop").json()
    assert stopped["recording_complete"] is False
    assert stopped["last_seq"] == 249 and "10 samples missing (seq 10-19)" in stopped["incomplete_reason"]
    assert len(stored(env, sid)) == 240


def test_acknowledged_only_after_commit(env) -> None:
    store = env.svc.store
    client = env.client(Role.CLINICIAN)
    start_session(env, client)
    recorder = env.svc.recorder
    env.controller.produce(20)
    recorder.ingest(env.controller.receive(0))
    assert recorder.acknowledged_seq is None  # buffered, not committed
    # Another connection sees nothing yet: the batch is not in the database.
    assert sqlite3.connect(store.path).execute("SELECT COUNT(*) FROM sample_blocks").fetchone()[0] == 0
    recorder.flush()
    assert recorder.acknowledged_seq == 19
    assert (
        sqlite3.connect(store.path).execute("SELECT SUM(sample_count) FROM sample_blocks").fetchone()[0] == 20
    )
    env.controller.produce(20, drop={25})
    recorder.ingest(env.controller.receive(0))
    recorder.flush()
    assert recorder.acknowledged_seq == 24  # the hole at 25 holds the acknowledgement back


def test_every_channel_is_stored_exactly(env) -> None:
    client = env.client(Role.CLINICIAN)
    _, sid = start_session(env, client)
    env.controller.fault = "E_FOLLOWING"
    made = env.controller.produce(30)
    env.pump()
    conn = env.svc.store.reader()
    back = to_samples(read_table(conn, sid))
    conn.close()
    assert back == made
    assert isinstance(made[0], TelemetrySample)


def test_crash_while_recording_leaves_an_incomplete_session(env, tmp_path) -> None:
    client = env.client(Role.CLINICIAN)
    _, sid = start_session(env, client)
    env.controller.produce(120)
    env.pump()
    env.controller.produce(30)
    env.svc.hub.pump_once()  # in the buffer, never committed: lost with the process
    # The process dies here; a new backend starts on the same file.
    closed = recover_interrupted(env.svc.store, env.clock() + 60)
    assert closed == [sid]
    row = env.svc.store.query_one("SELECT * FROM sessions WHERE id = ?", (sid,))
    assert row["state"] == "aborted" and row["recording_complete"] == 0
    assert row["last_seq"] == 119 and "last sample seq 119" in row["incomplete_reason"]
    events = env.svc.store.query_all(
        "SELECT kind, detail_json FROM session_events WHERE session_id = ?", (sid,)
    )
    assert ("fault", json.dumps({"code": "recording_interrupted"})) in [
        (e["kind"], e["detail_json"]) for e in events
    ]


def test_estop_from_any_screen_stops_device_and_session(env) -> None:
    client = env.client(Role.CLINICIAN)
    _, sid = start_session(env, client)
    env.controller.produce(40)
    env.pump()
    admin = env.client(Role.ADMIN)
    assert admin.post("/api/device/estop", json={"reason": "patient distress"}).status_code == 200
    assert env.controller.estops == ["patient distress"]
    session = client.get(f"/api/sessions/{sid}").json()
    assert session["state"] == "aborted" and session["sample_count"] == 40
    assert "estop" in [e["kind"] for e in client.get(f"/api/sessions/{sid}/events").json()]
    actions = [r["action"] for r in env.svc.store.query_all("SELECT action FROM audit_log")]
    assert "estop" in actions and "session.start" in actions


def test_controller_refusal_is_409_with_its_reason_and_no_link_is_503(env, tmp_path) -> None:
    client = env.client(Role.CLINICIAN)
    env.controller.refuse[CommandKind.ENABLE] = "drive not calibrated"
    patient = env.create_patient(client)
    session = client.post(
        "/api/sessions", json={"patient_id": patient["id"], "mode": "transparent", "device": "simulated"}
    ).json()
    refused = client.post(f"/api/sessions/{session['id']}/start")
    assert refused.status_code == 409 and "drive not calibrated" in refused.text
    assert client.get(f"/api/sessions/{session['id']}").json()["state"] == "created"
    assert env.svc.recorder.session_id is None  # the recorder let go of the session that did not start
    del env.controller.refuse[CommandKind.ENABLE]
    other = client.post(
        "/api/sessions", json={"patient_id": patient["id"], "mode": "transparent", "device": "simulated"}
    ).json()
    assert client.post(f"/api/sessions/{other['id']}/start").status_code == 200
    client.post(f"/api/sessions/{other['id']}/stop")
    env.svc.link = None
    assert client.post(f"/api/sessions/{session['id']}/start").status_code == 503
    missing = client.post(
        "/api/sessions",
        json={"patient_id": patient["id"], "mode": "variable_impedance", "device": "simulated"},
    )
    assert missing.status_code == 422 and "schedule_version_id" in missing.text
    serial = client.post(
        "/api/sessions", json={"patient_id": patient["id"], "mode": "transparent", "device": "real"}
    )
    assert serial.status_code == 422 and "device_serial" in serial.text


def test_only_one_open_session(env) -> None:
    client = env.client(Role.CLINICIAN)
    start_session(env, client)
    patient = env.create_patient(client)
    other = client.post(
        "/api/sessions", json={"patient_id": patient["id"], "mode": "transparent", "device": "simulated"}
    ).json()
    busy = client.post(f"/api/sessions/{other['id']}/start")
    assert busy.status_code == 409 and "still open" in busy.text


def test_recorder_batches_large_streams(env) -> None:
    recorder = Recorder(env.svc.store, env.controller, env.clock, batch_size=500)
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client)
    sid = client.post(
        "/api/sessions", json={"patient_id": patient["id"], "mode": "transparent", "device": "simulated"}
    ).json()["id"]
    recorder.begin(sid)
    recorder.ingest(env.controller.produce(400))
    assert stored(env, sid) == []  # below the batch size: buffered
    recorder.ingest(env.controller.produce(400))
    assert len(stored(env, sid)) == 800  # batch size reached: one transaction
    recorder.ingest(env.controller.produce(400))
    assert len(stored(env, sid)) == 800
    result = recorder.finish()
    assert result.complete and result.sample_count == 1200 and len(stored(env, sid)) == 1200


def test_faults_become_events_and_audit_records_once(env) -> None:
    client = env.client(Role.CLINICIAN)
    _, sid = start_session(env, client)
    env.controller.produce(10)
    env.controller.fault = "E_FOLLOWING_ERROR"
    env.controller.produce(10)
    env.pump()
    env.controller.produce(10)
    env.pump()
    faults = [e for e in client.get(f"/api/sessions/{sid}/events").json() if e["kind"] == "fault"]
    assert (
        len(faults) == 1
        and faults[0]["detail"]["code"] == "E_FOLLOWING_ERROR"
        and faults[0]["detail"]["seq"] == 10
    )
    audit = [r for r in env.svc.store.query_all("SELECT * FROM audit_log") if r["action"] == "fault"]
    assert [(r["target_type"], r["target_id"]) for r in audit] == [("session", sid)]


def test_fixed_impedance_runs_the_first_phase(env) -> None:
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client)
    phases = env.phases()
    phases[0].update(reference="equilibrium", equilibrium_angle_deg=20.0, damping_nm_s_per_rad=3)
    env.start_session(client, patient["id"], phases=phases, mode="fixed_impedance")
    mode_args = next(a for k, a in env.controller.commands if k is CommandKind.SET_MODE)
    assert mode_args["mode"] == "fixed_impedance" and mode_args["stiffness_nm_per_rad"] == 100
    assert (
        mode_args["damping_nm_s_per_rad"] == 3 and abs(mode_args["equilibrium_angle_rad"] - 0.349066) < 1e-6
    )
