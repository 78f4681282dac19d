"""The PDF report read back as text: labelled results with units, the schedule, named events at
session time; no raw keys, codes without a name, or controller clock readings."""

from __future__ import annotations

import io
import re

import pytest
from pypdf import PdfReader

from backend.context import Role
from backend.export.report_words import FAULTS, METRICS
from controller.safety.faults import FaultCode


@pytest.fixture
def report_text(env) -> str:
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client, first_name="Joana", last_name="Zimmermann", record_number="MRN-78")
    version = client.post(
        f"/api/patients/{patient['id']}/schedules", json={"name": "gait", "phases": env.phases()}
    ).json()["latest"]["id"]
    sid = client.post(
        "/api/sessions",
        json={
            "patient_id": patient["id"],
            "schedule_version_id": version,
            "mode": "variable_impedance",
            "device": "simulated",
        },
    ).json()["id"]
    client.post(f"/api/sessions/{sid}/start")
    env.controller.fault = ""
    env.controller.produce(400)
    env.controller.fault = FaultCode.TORQUE_LIMIT.value
    env.controller.produce(100)
    env.pump()
    client.post(f"/api/sessions/{sid}/events", json={"text": "Joana felt well"})
    client.post(f"/api/sessions/{sid}/stop")
    pdf = client.get(f"/api/sessions/{sid}/export/pdf")
    assert pdf.status_code == 200
    reader = PdfReader(io.BytesIO(pdf.content))
    images = sum(len(page.images) for page in reader.pages)
    assert images == 1, "the whole-session charts"
    return "\n".join(page.extract_text() for page in reader.pages)


def test_results_are_labelled_with_units(report_text: str) -> None:
    for line in METRICS:
        assert line.label in report_text, line.label
    for unit in ("steps/min", "N·m/rad", " J positive", "µs mean period", "°"):
        assert unit in report_text, unit
    for raw in ("loop_period_mean_us", "variable_impedance", "rms_torque_error", "_nm", "e+0"):
        assert raw not in report_text, raw
    assert "Variable impedance (schedule)" in report_text


def test_schedule_is_in_the_report(report_text: str) -> None:
    assert "Schedule: gait (version 1)" in report_text
    assert "100 N·m/rad" in report_text and "25 N·m/rad" in report_text
    assert "normal gait" in report_text


def test_events_are_named_at_session_time(report_text: str) -> None:
    events = report_text[report_text.index("Events (session time, min:s)") :]
    assert "Started" in events and "Finished" in events and "Note" in events
    assert FAULTS[FaultCode.TORQUE_LIMIT] in events and "(code torque_limit)" in events
    assert "Joana felt well" in events
    # Session time, never the controller's or the wall clock's seconds.
    assert re.search(r"\b0:0\d\b", events)
    assert not re.search(r"\d{6,}", events)


def test_every_fault_has_a_name() -> None:
    assert set(FAULTS) == set(FaultCode)
