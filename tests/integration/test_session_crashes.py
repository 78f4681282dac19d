"""Sessions survive a crash, across processes: `genu sim`, `genu controller` and `genu serve` as
real processes on one SQLite file.

- The backend killed with SIGKILL five times during a session and restarted each time: the session
  resumes and its record holds every sample from its first to its last, those published while no
  backend ran included (they come back from the controller's ring buffer).
- The controller killed with SIGKILL: within 1 s the session is aborted with the reason and the time,
  the record is closed naming it, the device status says `controller_lost`, and a restarted
  controller needs the explicit fault reset.
"""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx
import pytest

from controller.link.messages import CommandKind
from controller.processes import free_ports, genu_argv
from tests.integration.orthosis import TEST_SESSION, Orthosis, calibrate, running_orthosis

PASSWORD = "genu-integration-password-1"
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def calibration_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return calibrate(tmp_path_factory.mktemp("calibration"))


def _create_clinician(db: Path, env: dict[str, str]) -> None:
    argv = [*genu_argv("admin", "--db", str(db), "create", "--username", "clin", "--role", "clinician",
                       "--display-name", "Clin", "--password-stdin")]  # fmt: skip
    subprocess.run(argv, input=PASSWORD + "\n", text=True, env=env, cwd=ROOT, check=True, capture_output=True)


class Backend:
    """`genu serve` on the orthosis' link, restartable, with a logged-in clinician's HTTP client."""

    def __init__(self, o: Orthosis, tmp: Path) -> None:
        e = o.endpoints
        self.db = tmp / "genu.sqlite"
        self.port = free_ports(1)[0]
        self.url = f"http://127.0.0.1:{self.port}"
        self.env = {
            **o.env,
            "GENU_CONTROLLER_COMMAND_ENDPOINT": e.command,
            "GENU_CONTROLLER_TELEMETRY_ENDPOINT": e.telemetry,
            "GENU_CONTROLLER_ESTOP_ENDPOINT": e.estop,
            "GENU_DB_PATH": str(self.db),
        }
        self.log = tmp / "backend.log"
        with self.log.open("ab") as log:  # the zygote and the backends it forks hold their own descriptor
            self.zygote = subprocess.Popen(
                [sys.executable, "-m", "tests.integration.warm_backend",
                 "--port", str(self.port), "--db", str(self.db), "--viser-port", "0"],
                env=self.env, cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log,
            )  # fmt: skip
        self.pid = 0
        _create_clinician(self.db, self.env)
        self.start()

    def _running(self) -> bool:
        try:
            os.kill(self.pid, 0)
        except ProcessLookupError:
            return False
        return True

    def start(self) -> None:
        """A new `genu serve`, forked by the zygote (tests/integration/warm_backend.py)."""
        assert self.zygote.stdin is not None and self.zygote.stdout is not None
        self.zygote.stdin.write(b"go\n")
        self.zygote.stdin.flush()
        self.pid = int(self.zygote.stdout.readline())
        deadline = time.monotonic() + 120  # imports alone take tens of seconds on a loaded machine
        while True:
            assert self._running(), self.log.read_text()[-3000:]
            assert time.monotonic() < deadline, "the backend did not answer /api/health"
            try:
                if httpx.get(f"{self.url}/api/health", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                time.sleep(0.1)
        self.client = httpx.Client(base_url=self.url, headers={"Origin": self.url}, timeout=20)
        csrf = self.client.post("/api/auth/login", json={"username": "clin", "password": PASSWORD})
        csrf.raise_for_status()
        self.client.headers["X-Genu-CSRF"] = csrf.json()["csrf_token"]

    def kill(self) -> None:
        """SIGKILL, no orderly exit; returns once the process is gone."""
        self.client.close()
        os.kill(self.pid, signal.SIGKILL)
        while self._running():
            time.sleep(0.005)

    def close(self) -> None:
        if self._running():
            os.kill(self.pid, signal.SIGTERM)
            end = time.monotonic() + 10
            while self._running() and time.monotonic() < end:
                time.sleep(0.02)
            if self._running():
                os.kill(self.pid, signal.SIGKILL)
        assert self.zygote.stdin is not None
        self.zygote.stdin.close()  # the zygote exits at the end of its input
        try:
            self.zygote.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self.zygote.kill()
            self.zygote.wait()

    def post(self, path: str, body: object = None) -> dict[str, object]:
        reply = self.client.post(path, json=body)
        assert reply.status_code in (200, 201), f"{path}: {reply.status_code} {reply.text}"
        data: dict[str, object] = reply.json()
        return data

    def session(self) -> int:
        """A transparent session on a new demo patient, started."""
        self._patients = getattr(self, "_patients", 0) + 1
        patient = self.post(
            "/api/patients",
            {"record_number": f"INT-{self._patients}", "first_name": "Ina", "last_name": "Test",
             "birth_date": "1970-01-01", "sex": "female", "body_mass_kg": 70.0, "height_m": 1.7,
             "treated_side": "right", "diagnosis": "", "notes": "", "knee_min_deg": 0.0, "knee_max_deg": 95.0,
             "torque_limit_nm": 8.0, "is_demo": True},
        )  # fmt: skip
        created = self.post("/api/sessions", {"patient_id": patient["id"], "mode": "transparent",
                                              "device": "simulated"})  # fmt: skip
        session_id = int(created["id"])  # type: ignore[call-overload]
        assert self.post(f"/api/sessions/{session_id}/start")["state"] == "running"
        return session_id


@contextmanager
def _stack(tmp: Path, calibration_dir: Path) -> Iterator[tuple[Orthosis, Backend]]:
    with running_orthosis(tmp, calibration_dir) as o:
        o.ok(CommandKind.CLOSE_SESSION, {"session": TEST_SESSION["session"]})  # the backend opens its own
        backend = Backend(o, tmp)
        try:
            yield o, backend
        finally:
            backend.close()


def _stored_seqs(db: Path, session_id: int) -> tuple[int, int, int]:
    with sqlite3.connect(db) as conn:
        first, last, count = conn.execute(
            "SELECT first_seq, last_seq, sample_count FROM sessions WHERE id = ?", (session_id,)
        ).fetchone()
    return int(first), int(last), int(count)


# Six starts of `genu serve` (its imports take 5 s on an idle machine, over a minute at load 20).
@pytest.mark.timeout(900)
def test_backend_kill_9_five_times_mid_session_loses_no_sample_the_ring_held(
    tmp_path: Path, calibration_dir: Path
) -> None:
    with _stack(tmp_path, calibration_dir) as (o, backend):
        seq_before = int(o.ok(CommandKind.STATUS).data["seq"])
        session_id = backend.session()
        seq_started = int(o.ok(CommandKind.STATUS).data["seq"])
        uncommitted: list[int] = []
        for _ in range(5):
            time.sleep(0.5)
            before = _stored_seqs(backend.db, session_id)[1]
            backend.kill()
            at_kill = int(o.ok(CommandKind.STATUS).data["seq"])
            uncommitted.append(at_kill - before)  # published, not committed: only the ring has them
            time.sleep(0.5)
            backend.start()
        time.sleep(1.0)  # the recorder replays what it missed
        stopped = backend.post(f"/api/sessions/{session_id}/stop")
        events = backend.client.get(f"/api/sessions/{session_id}/events").json()
        first, last, count = _stored_seqs(backend.db, session_id)
    restarts = [e for e in events if e["kind"] == "fault" and e["detail"]["code"] == "backend_restarted"]
    print(
        f"backend kill -9 x5: samples published but not committed at each kill {uncommitted}; "
        f"record seq {first}..{last}, {count} samples, {last - first + 1 - count} missing, "
        f"complete {stopped['recording_complete']} {stopped['incomplete_reason']!r}"
    )
    assert len(restarts) == 5 and stopped["state"] == "stopped"
    assert seq_before <= first <= seq_started and count == last - first + 1
    assert stopped["recording_complete"] is True and not stopped["incomplete_reason"]


@pytest.mark.timeout(600)
def test_controller_kill_9_marks_the_session_interrupted_within_1_s_and_needs_a_reset(
    tmp_path: Path, calibration_dir: Path
) -> None:
    with _stack(tmp_path, calibration_dir) as (o, backend):
        session_id = backend.session()
        time.sleep(1.0)
        t_kill = o.kill_controller()
        state = ""
        while state != "aborted" and time.time() - t_kill < 5.0:
            state = str(backend.client.get(f"/api/sessions/{session_id}").json()["state"])
            time.sleep(0.02)
        t_marked = time.time()
        session = backend.client.get(f"/api/sessions/{session_id}").json()
        events = backend.client.get(f"/api/sessions/{session_id}/events").json()
        status = backend.client.get("/api/device/status").json()
        o.start_controller()
        o.ok(CommandKind.CLOSE_SESSION, {"session": TEST_SESSION["session"]})
        patient = backend.client.get(f"/api/sessions/{session_id}").json()["patient_id"]
        body = {"patient_id": patient, "mode": "transparent", "device": "simulated"}
        retry = backend.post("/api/sessions", body)
        refused = backend.client.post(f"/api/sessions/{retry['id']}/start")
        reset = backend.client.post("/api/device/reset-fault")
        after_reset = backend.client.get("/api/device/status").json()
    faults = [e["detail"] for e in events if e["kind"] == "fault"]
    lost = [d for d in faults if d.get("code") == "controller_lost"]
    marked_s = lost[0]["at_unix_s"] - t_kill if lost else float("nan")
    print(
        f"controller kill -9: session marked {marked_s:.3f} s after the kill "
        f"(seen by polling {t_marked - t_kill:.3f} s); reason {session['incomplete_reason']!r}"
    )
    assert session["state"] == "aborted" and lost and marked_s <= 1.0
    assert session["recording_complete"] is False and "controller lost at" in session["incomplete_reason"]
    assert status["fault"] == "controller_lost"
    assert refused.status_code == 409 and "reset the fault" in refused.text
    assert reset.status_code == 200 and after_reset["fault"] == "" and after_reset["connected"]
