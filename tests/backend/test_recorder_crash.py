"""A recording process killed with SIGKILL: every acknowledged sample survives, the session is closed
as incomplete at its last stored sample when the backend starts again."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

from backend.app import create_app
from backend.sample_store import read_table
from backend.settings import BackendSettings

CHILD = textwrap.dedent("""
    import os, signal, sys, time
    from pathlib import Path
    from backend.db import Store
    from backend.recorder import Recorder
    from backend.settings import BackendSettings
    from controller.link.messages import TelemetrySample

    store = Store(Path(sys.argv[1]), BackendSettings().migrations_dir)
    with store.write() as db:
        db.execute("INSERT INTO accounts (username, display_name, role, password_hash, created_at_unix_s)"
                   " VALUES ('c', 'C', 'clinician', 'x', 0)")
        db.execute("INSERT INTO patients (record_number, first_name, last_name, birth_date, sex,"
                   " body_mass_kg, height_m, treated_side, knee_min_deg, knee_max_deg, torque_limit_nm,"
                   " created_by, created_at_unix_s, updated_at_unix_s)"
                   " VALUES ('R', 'A', 'B', '1970-01-01', 'male', 70, 1.7, 'left', 0, 60, 5, 1, 0, 0)")
        db.execute("INSERT INTO sessions (patient_id, mode, torque_controller, device_kind, device_serial,"
                   " state, created_by, created_at_unix_s) VALUES (1, 'transparent', 'hinf', 'simulated', '',"
                   " 'running', 1, 0)")
    recorder = Recorder(store, None, time.monotonic, batch_size=100)
    recorder.begin(1)
    base = ("operation_enabled", "transparent", "hinf", "", 0.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
            0.0, 0.0, 0.0, 0.0, 5000.0, 50.0, False, 0, "")
    for seq in range(100_000):
        recorder.ingest([TelemetrySample(seq, seq * 0.005, 1.8e9, *base)])
        if recorder.acknowledged_seq is not None and recorder.acknowledged_seq >= 1234:
            print(recorder.acknowledged_seq, flush=True)
            os.kill(os.getpid(), signal.SIGKILL)  # no flush, no close: as a power cut to the process
""")


def test_killed_recorder_keeps_every_acknowledged_sample(tmp_path: Path) -> None:
    db_path = tmp_path / "crash.sqlite"
    child = subprocess.run(
        [sys.executable, "-c", CHILD, str(db_path)],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "PYTHONPATH": os.getcwd()},
    )
    assert child.returncode == -signal.SIGKILL, child.stderr
    acknowledged = int(child.stdout.split()[-1])
    assert acknowledged >= 1234

    app = create_app(BackendSettings(db_path=db_path, frontend_dist=tmp_path / "none"), pump=False)
    store = app.state.services.store
    conn = store.reader()
    seqs = read_table(conn, 1).column("seq").to_pylist()
    conn.close()
    assert seqs == list(range(acknowledged + 1))
    session = store.query_one("SELECT * FROM sessions WHERE id = 1")
    assert session is not None
    assert session["state"] == "aborted" and session["recording_complete"] == 0
    assert (
        session["last_seq"] == acknowledged
        and f"last sample seq {acknowledged}" in session["incomplete_reason"]
    )
    store.close()
