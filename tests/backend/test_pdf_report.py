"""The PDF report read back as text: labelled results with units, the schedule, named events at
session time; no raw keys, codes without a name, or controller clock readings."""

from __future__ import annotations

import io
import re

import pytest
from pypdf import PdfReader

from backend.context import Role
from backend.export.report_words import FAULTS, METRICS, report_date
from controller.safety.faults import FaultCode
from tests.backend.conftest import ProgressRecord


@pytest.fixture
def report_text(env) -> str:
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client, first_name="Joana", last_name="Zimmermann", record_number="MRN-78")
    sid = env.start_session(client, patient["id"])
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
    assert images == 2, "the whole-session charts and the progress chart"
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


def _pdf(record: ProgressRecord, session_id: int) -> tuple[str, int]:
    client = record.env.client(Role.CLINICIAN)
    pdf = client.get(f"/api/sessions/{session_id}/export/pdf")
    assert pdf.status_code == 200, pdf.text
    reader = PdfReader(io.BytesIO(pdf.content))
    text = "\n".join(page.extract_text() for page in reader.pages)
    return text, sum(len(page.images) for page in reader.pages)


def test_progress_up_to_the_session_is_in_the_report(progress_record: ProgressRecord) -> None:
    client = progress_record.env.client(Role.CLINICIAN)
    progress = client.get(f"/api/patients/{progress_record.patient['id']}/progress").json()
    fixed, assisted = progress["sessions"]
    first, later = progress["assessments"]

    text, images = _pdf(progress_record, progress_record.assisted_session)
    assert images == 2, "the whole-session charts and the progress chart"
    section = text[text.index("Progress up to this session") :]
    flat = " ".join(section.split())  # table cells wrap their words over lines
    assert (
        report_date(fixed["started_at_unix_s"]) in flat and report_date(assisted["started_at_unix_s"]) in flat
    )
    # The adaptive session's support at its end, from its recording, beside the fixed session's.
    end = [f"{p['stiffness_nm_per_rad']:.0f} N·m/rad" for p in assisted["support"]]
    assert f"0-60 %: {end[0]}, 60-100 %: {end[1]} (adapted (assist as needed))" in flat
    assert "0-60 %: 100 N·m/rad, 60-100 %: 25 N·m/rad (as scheduled)" in flat
    assert f"{assisted['knee_rom_deg']:.1f}°" in flat
    # The assessments done by the end of this session: the first, not the one after it.
    assessments = flat[flat.index("Assessments") :]
    assert report_date(first["finished_at_unix_s"]) in assessments
    assert f"{first['passive_stiffness_nm_per_rad']:.1f} N·m/rad" in assessments
    assert f"{first['catch_angle_deg']:.0f}° above {first['catch_speed_deg_per_s']:.0f} °/s" in assessments
    assert f"Tardieu X {first['tardieu_x']}" in assessments
    assert report_date(later["finished_at_unix_s"]) not in assessments
    for raw in ("_nm", "assist_as_needed", "velocity_resistance", "None"):
        assert raw not in section, raw

    earlier, _ = _pdf(progress_record, progress_record.fixed_session)
    flat = " ".join(earlier[earlier.index("Progress up to this session") :].split())
    assert report_date(assisted["started_at_unix_s"]) not in flat and "assist as needed" not in flat
