"""Audit log: hash chain, append-only, tamper detection; `genu admin create` and `verify-audit`."""

from __future__ import annotations

import io
import sqlite3
import sys

import pytest

from backend import admin_cli
from backend.audit_chain import verify_chain
from backend.context import Role


def busy_log(env) -> None:
    clinician = env.client(Role.CLINICIAN)
    patient = env.create_patient(clinician)
    clinician.get(f"/api/patients/{patient['id']}")
    clinician.patch(f"/api/patients/{patient['id']}", json={"notes": "n"})


def test_chain_is_intact_and_sql_cannot_edit_it(env) -> None:
    busy_log(env)
    with env.svc.store.read() as db:
        verdict = verify_chain(db)
    assert verdict.ok and verdict.records >= 4
    conn = sqlite3.connect(env.svc.store.path)
    with pytest.raises(sqlite3.IntegrityError, match="append-only"):
        conn.execute("UPDATE audit_log SET action = 'nothing' WHERE id = 2")
    with pytest.raises(sqlite3.IntegrityError, match="append-only"):
        conn.execute("DELETE FROM audit_log WHERE id = 2")
    conn.close()
    admin = env.client(Role.ADMIN)
    assert admin.get("/api/audit/verify").json()["ok"] is True
    assert {r["action"] for r in admin.get("/api/audit").json()} >= {
        "login",
        "patient.create",
        "patient.read",
    }


def _tamper(env, sql: str) -> None:
    conn = sqlite3.connect(env.svc.store.path)
    conn.execute("DROP TRIGGER audit_log_no_update")
    conn.execute("DROP TRIGGER audit_log_no_delete")
    conn.execute(sql)
    conn.commit()
    conn.close()


@pytest.mark.parametrize(
    ("sql", "problem"),
    [
        ("UPDATE audit_log SET account_id = 99 WHERE id = 3", "does not match its hash"),
        ("DELETE FROM audit_log WHERE id = 3", "missing"),
        ("UPDATE audit_log SET prev_sha256 = sha256 WHERE id = 4", "link broken"),
    ],
)
def test_tampering_is_detected_by_api_and_cli(env, sql, problem, capsys) -> None:
    busy_log(env)
    _tamper(env, sql)
    verdict = env.client(Role.ADMIN).get("/api/audit/verify").json()
    assert verdict["ok"] is False and problem in verdict["problem"] and verdict["first_bad_id"] in (3, 4)
    code = admin_cli.main(["--db", str(env.svc.store.path), "verify-audit"])
    assert code == 1 and "TAMPERED" in capsys.readouterr().err


def test_admin_create_reads_password_from_stdin_and_logs_in(env, monkeypatch, capsys) -> None:
    monkeypatch.setattr(sys, "stdin", io.StringIO("a long passphrase\n"))
    code = admin_cli.main(
        [
            "--db",
            str(env.svc.store.path),
            "create",
            "--username",
            "dr.silva",
            "--role",
            "clinician",
            "--display-name",
            "Dr Silva",
            "--password-stdin",
        ]
    )
    assert code == 0 and "created account" in capsys.readouterr().out
    client = env.client()
    env.login(client, "dr.silva", "a long passphrase")
    assert client.get("/api/auth/me").json()["user"]["display_name"] == "Dr Silva"
    assert admin_cli.main(["--db", str(env.svc.store.path), "verify-audit"]) == 0


def test_admin_create_refuses_short_password_and_duplicates(env, monkeypatch, capsys) -> None:
    monkeypatch.setattr(sys, "stdin", io.StringIO("short\n"))
    assert (
        admin_cli.main(
            ["--db", str(env.svc.store.path), "create", "--username", "x.y.z", "--role", "trainee"]
        )
        == 2
    )
    assert "at least" in capsys.readouterr().err
    monkeypatch.setattr(sys, "stdin", io.StringIO("a long passphrase\n"))
    assert (
        admin_cli.main(
            ["--db", str(env.svc.store.path), "create", "--username", "clinician", "--role", "trainee"]
        )
        == 2
    )
    assert "taken" in capsys.readouterr().err


def test_accounts_api(env) -> None:
    admin = env.client(Role.ADMIN)
    created = admin.post(
        "/api/accounts",
        json={
            "username": "nurse.ana",
            "display_name": "Ana",
            "role": "trainee",
            "password": "long enough pw",
        },
    )
    assert created.status_code == 201 and created.json()["role"] == "trainee"
    assert (
        admin.post(
            "/api/accounts",
            json={
                "username": "nurse.ana",
                "display_name": "Ana",
                "role": "trainee",
                "password": "long enough pw",
            },
        ).status_code
        == 409
    )
    weak = admin.post(
        "/api/accounts", json={"username": "weak", "display_name": "W", "role": "trainee", "password": "123"}
    )
    assert weak.status_code == 422 and "password" in weak.text
    aid = created.json()["id"]
    promoted = admin.patch(f"/api/accounts/{aid}", json={"role": "clinician", "password": "another long pw"})
    assert promoted.json()["role"] == "clinician"
    client = env.client()
    env.login(client, "nurse.ana", "another long pw")
    assert client.get("/api/auth/me").json()["user"]["role"] == "clinician"
    me = admin.get("/api/auth/me").json()["user"]["id"]
    assert admin.patch(f"/api/accounts/{me}", json={"active": False}).status_code == 409
    listed = admin.get("/api/accounts").json()
    assert "password_hash" not in listed[0] and {a["username"] for a in listed} >= {"admin", "nurse.ana"}


def test_demo_accounts_get_fresh_random_passwords(env) -> None:
    from backend.demo_accounts import create_demo_accounts

    first = create_demo_accounts(env.svc.store, env.clock())
    second = create_demo_accounts(env.svc.store, env.clock())
    assert set(first) == {"demo.admin", "demo.clinician", "demo.trainee"}
    assert all(first[u] != second[u] and len(second[u]) >= 12 for u in first)
    client = env.client()
    assert (
        client.post(
            "/api/auth/login", json={"username": "demo.trainee", "password": first["demo.trainee"]}
        ).status_code
        == 401
    )
    env.login(client, "demo.trainee", second["demo.trainee"])
    assert client.get("/api/auth/me").json()["user"]["role"] == "trainee"


def _long_log(env, reads: int = 25) -> None:
    clinician = env.client(Role.CLINICIAN)
    patient = env.create_patient(clinician)
    for _ in range(reads):
        clinician.get(f"/api/patients/{patient['id']}")


def _verdict(env, capsys) -> tuple[dict, int, str]:  # type: ignore[type-arg]
    verdict = env.client(Role.ADMIN).get("/api/audit/verify").json()
    code = admin_cli.main(["--db", str(env.svc.store.path), "verify-audit"])
    return verdict, code, capsys.readouterr().err


def test_cutting_off_the_newest_records_is_detected(env, capsys) -> None:
    _long_log(env)
    newest = env.svc.store.query_one("SELECT max(id) AS n FROM audit_log")["n"]
    _tamper(env, f"DELETE FROM audit_log WHERE id > {newest - 20}")
    with env.svc.store.read() as db:
        assert verify_chain(db).ok  # the chain alone cannot see it ...
    verdict, code, err = _verdict(env, capsys)
    assert verdict["ok"] is False and "missing" in verdict["problem"]  # ... the anchor does
    # the admin's own sign-in for the check chained on after the cut; the anchor still names `newest`
    assert verdict["first_bad_id"] == verdict["records"] + 1 and verdict["records"] < newest
    assert code == 1 and "TAMPERED" in err


def test_an_edit_with_every_later_hash_recomputed_is_detected(env, capsys) -> None:
    from backend.audit_chain import record_sha256

    _long_log(env, reads=5)
    conn = sqlite3.connect(env.svc.store.path)
    conn.row_factory = sqlite3.Row
    conn.execute("DROP TRIGGER audit_log_no_update")
    rows = [dict(r) for r in conn.execute("SELECT * FROM audit_log ORDER BY id")]
    rows[2]["account_id"] = 99  # the forged edit
    prev = rows[0]["prev_sha256"]
    for row in rows:  # an attacker who knows the scheme re-chains everything after it
        record = {k: row[k] for k in ("id", "at_unix_s", "account_id", "action", "target_type", "target_id")}
        digest = record_sha256(prev, record)
        conn.execute(
            "UPDATE audit_log SET account_id = ?, prev_sha256 = ?, sha256 = ? WHERE id = ?",
            [row["account_id"], prev, digest, row["id"]],
        )
        prev = digest
    conn.commit()
    conn.close()
    with env.svc.store.read() as db:
        assert verify_chain(db).ok
    verdict, code, _ = _verdict(env, capsys)
    assert verdict["ok"] is False and "rewritten" in verdict["problem"] and code == 1


def test_a_removed_or_forged_anchor_is_reported(env, capsys) -> None:
    import json

    _long_log(env, reads=3)
    anchor = env.svc.anchor
    assert anchor is not None and oct(anchor.head_path.stat().st_mode & 0o777) == "0o600"
    assert oct(anchor.key_path.stat().st_mode & 0o777) == "0o600"
    saved = anchor.head_path.read_text()
    forged = json.loads(saved)
    forged["id"] = 2
    anchor.head_path.write_text(json.dumps(forged))
    verdict, code, _ = _verdict(env, capsys)
    assert verdict["ok"] is False and "MAC" in verdict["problem"] and code == 1
    anchor.head_path.unlink()
    verdict, code, _ = _verdict(env, capsys)
    assert verdict["ok"] is False and "missing" in verdict["problem"] and code == 1


def test_records_written_without_the_anchor_are_counted_not_alarmed(env) -> None:
    """A crash between a commit and the anchor's write leaves the newest records unanchored."""
    _long_log(env, reads=2)
    env.svc.store.after_commit = None  # as if the process died before writing the anchor
    env.client(Role.CLINICIAN).get("/api/auth/me")
    with env.svc.store.write() as db:
        from backend.audit_chain import append

        append(db, at_unix_s=0.0, account_id=None, action="x", target_type="t", target_id=None)
    verdict = env.client(Role.ADMIN).get("/api/audit/verify").json()
    assert verdict["ok"] is True and verdict["unanchored"] >= 1


def test_the_database_file_is_private(env) -> None:
    env.create_patient(env.client(Role.CLINICIAN))  # a write: the -wal and -shm files exist
    path = env.svc.store.path
    for file in (path, path.with_name(path.name + "-wal"), path.with_name(path.name + "-shm")):
        assert oct(file.stat().st_mode & 0o777) == "0o600", file
