"""`genu admin backup` during a recording and `restore`: every session reads back, the audit log
checks out, every file is private."""

from __future__ import annotations

import csv
import io
import sqlite3
from pathlib import Path

from backend import admin_cli
from backend.app import create_app
from backend.context import Role
from tests.backend.conftest import login, settings_for


def _record(env, client, samples: int) -> int:  # type: ignore[no-untyped-def]
    patient = env.create_patient(client)
    sid = int(
        client.post(
            "/api/sessions", json={"patient_id": patient["id"], "mode": "transparent", "device": "simulated"}
        ).json()["id"]
    )
    client.post(f"/api/sessions/{sid}/start")
    env.controller.produce(samples)
    env.pump()
    return sid


def _csv_rows(client, sid: int) -> list[list[str]]:  # type: ignore[no-untyped-def]
    response = client.get(f"/api/sessions/{sid}/export/csv")
    assert response.status_code == 200
    return list(csv.reader(io.StringIO(response.text)))[1:]


def test_backup_during_a_recording_restores_every_session(env, tmp_path: Path, capsys) -> None:
    client = env.client(Role.CLINICIAN)
    done = _record(env, client, 300)
    client.post(f"/api/sessions/{done}/stop")
    recording = _record(env, client, 200)  # still recording while the copy is taken
    db = str(env.svc.store.path)
    assert admin_cli.main(["--db", db, "backup", str(tmp_path / "b1")]) == 0
    env.controller.produce(100)  # recorded after the copy: not in it
    env.pump()
    expected = {done: _csv_rows(client, done), recording: _csv_rows(client, recording)[:200]}
    assert "2 sessions" in capsys.readouterr().out
    for path in (tmp_path / "b1").iterdir():
        assert oct(path.stat().st_mode & 0o777) == "0o600", path
    assert oct((tmp_path / "b1").stat().st_mode & 0o777) == "0o700"

    target = tmp_path / "restored" / "genu.sqlite"
    assert admin_cli.main(["--db", str(target), "restore", str(tmp_path / "b1")]) == 0
    assert oct(target.stat().st_mode & 0o777) == "0o600"
    app = create_app(settings_for(tmp_path / "restored"), pump=False)
    try:
        from fastapi.testclient import TestClient

        restored = TestClient(app)
        login(restored, "clinician")
        sessions = {r["id"] for r in app.state.services.store.query_all("SELECT id FROM sessions")}
        assert sessions == set(expected)
        for sid, rows in expected.items():
            assert _csv_rows(restored, sid) == rows, sid  # every sample, as recorded
        admin = TestClient(app)
        login(admin, "admin")
        verdict = admin.get("/api/audit/verify").json()
        assert verdict["ok"] is True, verdict
    finally:
        app.state.services.store.close()


def test_restore_refuses_a_damaged_backup_and_backup_refuses_a_used_folder(
    env, tmp_path: Path, capsys
) -> None:
    env.client(Role.CLINICIAN)  # a login: an audit record
    db = str(env.svc.store.path)
    assert admin_cli.main(["--db", db, "backup", str(tmp_path / "b")]) == 0
    assert admin_cli.main(["--db", db, "backup", str(tmp_path / "b")]) == 2
    assert "not empty" in capsys.readouterr().err
    conn = sqlite3.connect(tmp_path / "b" / "genu.sqlite")
    conn.execute("DROP TRIGGER audit_log_no_delete")
    conn.execute("DELETE FROM audit_log WHERE id = (SELECT max(id) FROM audit_log)")
    conn.commit()
    conn.close()
    target = tmp_path / "r" / "genu.sqlite"
    assert admin_cli.main(["--db", str(target), "restore", str(tmp_path / "b")]) == 2
    assert "audit log" in capsys.readouterr().err and not target.exists()


def test_a_backup_while_the_recorder_writes_is_a_consistent_prefix(env, tmp_path: Path) -> None:
    import threading

    from backend.backup import backup, restore

    client = env.client(Role.CLINICIAN)
    sid = _record(env, client, 100)
    stop = threading.Event()

    def keep_recording() -> None:
        while not stop.is_set():
            env.controller.produce(20)
            env.pump()

    writer = threading.Thread(target=keep_recording)
    writer.start()
    try:
        for i in range(3):
            backup(env.svc.store.path, tmp_path / f"b{i}")
    finally:
        stop.set()
        writer.join()
    original = _csv_rows(client, sid)
    for i in range(3):
        target = tmp_path / f"r{i}" / "genu.sqlite"
        restore(tmp_path / f"b{i}", target)
        app = create_app(settings_for(tmp_path / f"r{i}"), pump=False)
        try:
            from fastapi.testclient import TestClient

            restored = TestClient(app)
            login(restored, "clinician")
            rows = _csv_rows(restored, sid)
            assert len(rows) >= 100 and rows == original[: len(rows)]  # no gap, no torn block
        finally:
            app.state.services.store.close()
