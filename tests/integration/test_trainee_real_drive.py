"""The trainee rule across processes: `genu sim`, `genu controller` and `genu serve` as real processes,
the simulated node answering with a real drive's identity.

`genu sim --test-only-present-as-real-drive` keeps the identity of the EDS (maxon's vendor id, the
name "EPOS", serial 0) instead of the simulator's own, so the controller reads and reports a real
drive, as it would on the orthosis. That flag exists for this test only (docs/safety.md). Whatever a
trainee's requests say (the device label "simulated", a direct enable, a fault reset, a calibration),
the drive is never enabled; a clinician on the same backend is not refused by the same rule.
"""

from __future__ import annotations

import subprocess
import threading
from pathlib import Path

import httpx
import pytest

from controller.link.messages import CommandKind
from controller.processes import genu_argv
from tests.integration.orthosis import calibrate, running_orthosis
from tests.integration.test_session_crashes import ROOT, Backend

TRAINEE_PASSWORD = "genu-trainee-password-1"
DEMO_PATIENT = {
    "record_number": "TRN-1", "first_name": "Tia", "last_name": "Trainee", "birth_date": "1980-01-01",
    "sex": "female", "body_mass_kg": 70.0, "height_m": 1.7, "treated_side": "right", "diagnosis": "",
    "notes": "", "knee_min_deg": 0.0, "knee_max_deg": 95.0, "torque_limit_nm": 8.0, "is_demo": True,
}  # fmt: skip


@pytest.fixture(scope="module")
def calibration_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return calibrate(tmp_path_factory.mktemp("calibration"))


def _trainee(backend: Backend) -> httpx.Client:
    argv = [*genu_argv("admin", "--db", str(backend.db), "create", "--username", "trainee",
                       "--role", "trainee", "--display-name", "Trainee", "--password-stdin")]  # fmt: skip
    subprocess.run(
        argv,
        input=TRAINEE_PASSWORD + "\n",
        text=True,
        env=backend.env,
        cwd=ROOT,
        check=True,
        capture_output=True,
    )
    client = httpx.Client(base_url=backend.url, headers={"Origin": backend.url}, timeout=20)
    login = client.post("/api/auth/login", json={"username": "trainee", "password": TRAINEE_PASSWORD})
    login.raise_for_status()
    client.headers["X-Genu-CSRF"] = login.json()["csrf_token"]
    return client


def test_a_trainee_cannot_enable_a_drive_the_controller_reports_as_real(
    tmp_path: Path, calibration_dir: Path
) -> None:
    with running_orthosis(tmp_path, calibration_dir, sim_args=("--test-only-present-as-real-drive",)) as o:
        status = o.ok(CommandKind.STATUS).data
        assert status["device_kind"] == "real", status.get("drive_identity")
        assert status["drive_identity"]["device_name"] == "EPOS"
        seen_states: set[str] = set()
        watching = threading.Event()

        def watch() -> None:  # every telemetry sample of the test: was the drive ever enabled?
            while not watching.is_set():
                seen_states.update(s.drive_state for s in o.telemetry.receive(0.05))

        watcher = threading.Thread(target=watch, daemon=True)
        watcher.start()
        backend = Backend(o, tmp_path)
        try:
            assert backend.client.get("/api/device/status").json()["device_kind"] == "real"
            trainee = _trainee(backend)
            answers: dict[str, httpx.Response] = {}
            answers["connect simulated"] = trainee.post("/api/device/connect", json={"device": "simulated"})
            answers["connect real"] = trainee.post("/api/device/connect", json={"device": "real"})
            patient = trainee.post("/api/patients", json=DEMO_PATIENT)
            assert patient.status_code == 201, patient.text
            created = trainee.post(
                "/api/sessions",
                json={"patient_id": patient.json()["id"], "mode": "transparent", "device": "simulated"},
            )
            if created.status_code == 201:  # the label is the client's: the start must still refuse
                answers["start"] = trainee.post(f"/api/sessions/{created.json()['id']}/start")
            else:
                answers["create session"] = created
            answers["enable"] = trainee.post("/api/device/enable")
            answers["reset fault"] = trainee.post("/api/device/reset-fault")
            answers["calibrate"] = trainee.post("/api/device/calibrate", json={"procedure": "backlash"})
            answers["sim fault"] = trainee.post(
                "/api/sim/faults", json={"fault": "over_current", "active": True}
            )
            for what, answer in answers.items():
                print(f"trainee {what}: {answer.status_code} {answer.text[:160]}")
            assert answers["connect simulated"].status_code == 409  # the controller drives the real one
            for what in ("connect real", "enable", "reset fault", "calibrate", "sim fault"):
                assert answers[what].status_code == 403, (what, answers[what].text)
            refused = answers.get("start", answers.get("create session"))
            assert refused is not None and refused.status_code in (403, 409), refused.text
            status = o.ok(CommandKind.STATUS).data
            assert status["enabled"] is False and status["drive_state"] != "operation_enabled"
            # The clinician on the same backend is not held by the trainee rule: the device answers.
            clinician = backend.client.post("/api/device/connect", json={"device": "real"})
            assert clinician.status_code == 200, clinician.text
            trainee.close()
        finally:
            watching.set()
            watcher.join(timeout=2.0)
            backend.close()
        assert seen_states and "operation_enabled" not in seen_states, sorted(seen_states)
