"""Numbered migrations: an empty database, a previous-version database, and refusals."""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import pytest

from backend.db import Store, connect, migrate, migration_files, schema_version, split_statements
from backend.settings import BackendSettings
from controller.errors import ConfigurationError

MIGRATIONS = BackendSettings().migrations_dir


def tables(path: Path) -> set[str]:
    with sqlite3.connect(path) as conn:
        return {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}


def test_empty_database_gets_every_migration_and_durable_pragmas(tmp_path: Path) -> None:
    store = Store(tmp_path / "a.sqlite", MIGRATIONS)
    assert store.version == len(migration_files(MIGRATIONS)) >= 3
    assert store.db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert store.db.execute("PRAGMA synchronous").fetchone()[0] == 2  # FULL
    without_rowid = store.db.execute("SELECT sql FROM sqlite_master WHERE name = 'sample_blocks'").fetchone()[
        0
    ]
    assert "WITHOUT ROWID" in without_rowid
    store.close()
    assert {"accounts", "patients", "sample_blocks", "audit_log", "install_secrets"} <= tables(
        tmp_path / "a.sqlite"
    )
    # Applying again is a no-op.
    store = Store(tmp_path / "a.sqlite", MIGRATIONS)
    assert store.version == len(migration_files(MIGRATIONS))
    store.close()


def test_previous_version_database_is_upgraded_with_its_data(tmp_path: Path) -> None:
    path = tmp_path / "old.sqlite"
    db = connect(path)
    assert migrate(db, MIGRATIONS, up_to=1) == 1
    db.execute(
        "INSERT INTO accounts (username, display_name, role, password_hash, created_at_unix_s)"
        " VALUES ('c', 'C', 'clinician', 'x', 0)"
    )
    db.execute(
        "INSERT INTO patients (record_number, first_name, last_name, birth_date, sex, body_mass_kg,"
        " height_m, treated_side, knee_min_deg, knee_max_deg, torque_limit_nm, created_by,"
        " created_at_unix_s, updated_at_unix_s) VALUES ('R1', 'A', 'B', '1970-01-01', 'male', 70, 1.7,"
        " 'left', 0, 60, 5, 1, 0, 0)"
    )
    db.execute(
        "INSERT INTO sessions (patient_id, mode, torque_controller, device_kind, device_serial, state,"
        " created_by, created_at_unix_s) VALUES (1, 'transparent', 'hinf', 'simulated', '', 'stopped', 1, 0)"
    )
    assert "sample_blocks" not in tables(path)
    db.close()

    store = Store(path, MIGRATIONS)
    assert store.version == len(migration_files(MIGRATIONS))
    row = store.query_one("SELECT * FROM sessions WHERE id = 1")
    assert row is not None
    assert row["sample_count"] == 0 and row["recording_complete"] is None and row["mode"] == "transparent"
    assert store.query_one("SELECT record_number FROM patients")["record_number"] == "R1"  # type: ignore[index]
    store.close()


def test_database_newer_than_the_code_is_refused(tmp_path: Path) -> None:
    newer = tmp_path / "migrations"
    shutil.copytree(MIGRATIONS, newer)
    (newer / f"{len(migration_files(MIGRATIONS)) + 1:04d}_future.sql").write_text(
        "CREATE TABLE future (x);\n"
    )
    Store(tmp_path / "n.sqlite", newer).close()
    with pytest.raises(ConfigurationError, match="newer than this Genu"):
        Store(tmp_path / "n.sqlite", MIGRATIONS)


def test_misnumbered_migration_is_refused(tmp_path: Path) -> None:
    bad = tmp_path / "migrations"
    shutil.copytree(MIGRATIONS, bad)
    skipped = len(migration_files(MIGRATIONS)) + 2  # one number left out
    (bad / f"{skipped:04d}_skipped.sql").write_text("CREATE TABLE t (x);\n")
    with pytest.raises(ConfigurationError, match="expected number"):
        migration_files(bad)


def test_failed_migration_rolls_back_and_stays_pending(tmp_path: Path) -> None:
    broken = tmp_path / "migrations"
    shutil.copytree(MIGRATIONS, broken)
    number = len(migration_files(MIGRATIONS)) + 1
    (broken / f"{number:04d}_broken.sql").write_text(
        "CREATE TABLE half (x);\nINSERT INTO nowhere VALUES (1);\n"
    )
    db = connect(tmp_path / "b.sqlite")
    with pytest.raises(sqlite3.OperationalError):
        migrate(db, broken)
    assert schema_version(db) == number - 1
    assert "half" not in {r[0] for r in db.execute("SELECT name FROM sqlite_master")}
    db.close()


def test_trigger_bodies_stay_whole() -> None:
    script = (
        "-- c\nCREATE TABLE t (x);\nCREATE TRIGGER g BEFORE DELETE ON t\n"
        "BEGIN SELECT RAISE(ABORT, 'no'); END;\n"
    )
    assert len(split_statements(script)) == 2
