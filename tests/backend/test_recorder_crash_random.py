"""The recorder killed with SIGKILL at random moments, 100 times, while a real controller link streams.

A zygote process imports the backend once, then forks one recorder process per run: each opens the
database (closing the session the previous run left open, as the backend does at start), records a
new session from the parent's LinkServer through ControllerLink, TelemetryHub and Recorder (the app's
code path) and prints every sequence number it acknowledged. The parent kills it after a random
delay (often in the middle of a commit), then checks `PRAGMA integrity_check` and that no
acknowledged sample is missing.
"""

from __future__ import annotations

import contextlib
import os
import queue
import random
import signal
import sqlite3
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

from backend.db import Store
from backend.recorder import recover_interrupted
from backend.sample_store import read_table
from backend.settings import BackendSettings
from controller.link import LinkEndpoints, LinkServer, Reply
from controller.link.messages import CommandKind, TelemetrySample

RUNS = 100
RATE_HZ = 2000.0

ZYGOTE = textwrap.dedent("""
    import os, sys, time
    from pathlib import Path
    from backend.db import Store
    from backend.device_link import ControllerLink
    from backend.recorder import Recorder, recover_interrupted
    from backend.telemetry_hub import TelemetryHub
    from controller.link import LinkClient, LinkEndpoints, TelemetrySubscriber

    db_path, migrations, command, telemetry, estop = sys.argv[1:6]

    def say(line):
        os.write(1, (line + "\\n").encode())  # one write: a kill cannot cut a line in two

    def record():
        store = Store(Path(db_path), Path(migrations))
        recover_interrupted(store, time.time())
        with store.write() as db:
            if not list(db.query("SELECT id FROM patients")):
                db.execute("INSERT INTO accounts (username, display_name, role, password_hash,"
                           " created_at_unix_s) VALUES ('c', 'C', 'clinician', 'x', 0)")
                db.execute("INSERT INTO patients (record_number, first_name, last_name, birth_date, sex,"
                           " body_mass_kg, height_m, treated_side, knee_min_deg, knee_max_deg,"
                           " torque_limit_nm, created_by, created_at_unix_s, updated_at_unix_s) VALUES"
                           " ('R', 'A', 'B', '1970-01-01', 'male', 70, 1.7, 'left', 0, 60, 5, 1, 0, 0)")
            session_id = db.execute(
                "INSERT INTO sessions (patient_id, mode, torque_controller, device_kind, device_serial,"
                " state, created_by, created_at_unix_s) VALUES (1, 'transparent', 'hinf', 'simulated',"
                " '', 'running', 1, 0)").lastrowid
        endpoints = LinkEndpoints(command, telemetry, estop)
        link = ControllerLink(LinkClient(endpoints), TelemetrySubscriber(endpoints.telemetry))
        # A short flush interval: many commits per run, so that kills often land inside one.
        recorder = Recorder(store, link, time.monotonic, flush_interval_s=0.01, replay_interval_s=0.05)
        hub = TelemetryHub(link, recorder, receive_timeout_s=0.005)
        recorder.begin(session_id)
        say(f"ready {os.getpid()} {session_id}")
        last = None
        while True:
            hub.pump_once()
            ack = recorder.acknowledged_seq
            if ack is not None and ack != last:
                say(f"ack {session_id} {ack}")  # after the commit: acknowledged
                last = ack

    while sys.stdin.readline():
        pid = os.fork()  # the zygote holds no threads, sockets or connections: a clean fork
        if pid == 0:
            try:
                record()
            finally:
                os._exit(1)
        _, status = os.waitpid(pid, 0)
        say(f"exit {pid} {status}")
""")


class Controller:
    """A LinkServer streaming at RATE_HZ from its own thread (as the controller's loop does)."""

    def __init__(self) -> None:
        self.server = LinkServer(LinkEndpoints.loopback_any())
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    @staticmethod
    def _handle(kind: CommandKind, args: dict[str, object]) -> Reply:
        return Reply.accept()

    def _run(self) -> None:
        seq = 0
        start = time.monotonic()
        while not self._stop.is_set():
            self.server.poll(self._handle)
            due = int((time.monotonic() - start) * RATE_HZ)
            while seq < due:
                self.server.publish(_sample(seq))
                seq += 1
            self.server.flush()
            time.sleep(0.001)
        self.server.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)


def _sample(seq: int) -> TelemetrySample:
    return TelemetrySample(
        seq, seq / RATE_HZ, 1.8e9, "operation_enabled", "transparent", "hinf", "", 0.0, 0.1, 0.0, 0.0,
        0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 500.0, 50.0, False, 0, "",
    )  # fmt: skip


def _check(db_path: Path, session_id: int, acknowledged: int | None) -> None:
    conn = sqlite3.connect(str(db_path))  # read-write: recovers the WAL as the next start would
    try:
        assert conn.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
        if acknowledged is None:
            return
        seqs = read_table(conn, session_id).column("seq").to_pylist()
    finally:
        conn.close()
    assert seqs == sorted(set(seqs)), "a sample stored twice or out of order"
    first = seqs[0]
    missing = set(range(first, acknowledged + 1)) - set(seqs)
    assert not missing, f"session {session_id}: acknowledged samples missing: {sorted(missing)[:10]}"


def test_sigkill_at_random_moments_loses_no_acknowledged_sample(tmp_path: Path) -> None:
    db_path = tmp_path / "crash.sqlite"
    migrations = BackendSettings().migrations_dir
    Store(db_path, migrations).close()  # the schema, before any recorder runs
    controller = Controller()
    e = controller.server.endpoints
    zygote = subprocess.Popen(
        [sys.executable, "-c", ZYGOTE, str(db_path), str(migrations), e.command, e.telemetry, e.estop],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": os.getcwd()},
    )
    assert zygote.stdin is not None and zygote.stdout is not None
    lines: queue.Queue[str] = queue.Queue()
    reader = threading.Thread(target=lambda: [lines.put(line) for line in zygote.stdout], daemon=True)  # type: ignore[union-attr]
    reader.start()
    rng = random.Random(7)
    pid = 0
    acknowledged: dict[int, int] = {}
    runs_with_samples = 0

    def next_line(timeout_s: float) -> str:
        try:
            return lines.get(timeout=timeout_s)
        except queue.Empty:
            raise AssertionError(f"the recorder process said nothing for {timeout_s} s") from None

    try:
        for run in range(RUNS):
            zygote.stdin.write("run\n")
            zygote.stdin.flush()
            first = next_line(60.0)
            word, pid_text, sid_text = first.split()
            assert word == "ready", first
            pid, session_id = int(pid_text), int(sid_text)
            # Every other kill comes a random moment after the recorder's first commit, so that half
            # land while it records however slowly a loaded machine starts it; the others any time.
            if run % 2 == 0:
                word, sid_text, ack_text = next_line(60.0).split()
                assert word == "ack" and int(sid_text) == session_id, (word, sid_text)
                acknowledged[session_id] = int(ack_text)
            time.sleep(rng.uniform(0.01, 0.2))
            os.kill(pid, signal.SIGKILL)
            while True:  # acks printed before the kill are acknowledged all the same
                parts = next_line(60.0).split()
                if parts[0] == "ack":
                    acknowledged[int(parts[1])] = int(parts[2])
                    continue
                assert parts[0] == "exit" and int(parts[1]) == pid, parts
                assert os.WIFSIGNALED(int(parts[2])) and os.WTERMSIG(int(parts[2])) == signal.SIGKILL
                break
            runs_with_samples += session_id in acknowledged
            _check(db_path, session_id, acknowledged.get(session_id))
    finally:
        if pid:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)  # a recorder left running by a failed check
        zygote.stdin.close()
        try:
            zygote.wait(timeout=10)
        except subprocess.TimeoutExpired:
            zygote.kill()
            zygote.wait()
        controller.close()
    assert runs_with_samples >= RUNS // 2, f"only {runs_with_samples} runs acknowledged any sample"

    # The next start closes the last run's session like all the others: aborted, incomplete, at its
    # last stored sample (never before an acknowledged one).
    store = Store(db_path, migrations)
    try:
        recover_interrupted(store, time.time())
        rows = store.query_all("SELECT id, state, recording_complete, last_seq FROM sessions")
    finally:
        store.close()
    assert len(rows) == RUNS
    for row in rows:
        assert row["state"] == "aborted" and row["recording_complete"] == 0
        if row["id"] in acknowledged:
            assert row["last_seq"] >= acknowledged[row["id"]]
