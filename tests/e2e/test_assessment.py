"""A knee assessment from the patient page on the whole system (simulated EPOS, controller,
backend): run it with the simulated patient seated and relaxed, watch its progress, read its
figures, open the schedule proposed from it, change a value, save it as a new schedule, and see the
progress plot across assessments."""

from __future__ import annotations

import re
import time
from typing import Any

import httpx
import pytest
from playwright.sync_api import expect

from tests.e2e.conftest import DEMO_PASSWORD

pytestmark = [pytest.mark.e2e, pytest.mark.slow]


def _prepare(base: str) -> int:
    """A patient of the test's own (knee range 0-110 deg, room around the seated shank's 90 deg)
    and the simulated patient relaxed."""
    with httpx.Client(base_url=base, headers={"Origin": base}, timeout=15) as c:
        r = c.post("/api/auth/login", json={"username": "clinician", "password": DEMO_PASSWORD})
        r.raise_for_status()
        csrf = {"X-Genu-CSRF": r.json()["csrf_token"]}
        body = {
            "record_number": "ASSESS-001", "first_name": "Ari", "last_name": "Assessed",
            "birth_date": "1975-01-01", "sex": "other", "body_mass_kg": 70.0, "height_m": 1.75,
            "treated_side": "left", "diagnosis": "", "notes": "", "knee_min_deg": 0.0,
            "knee_max_deg": 110.0, "torque_limit_nm": 8.0, "is_demo": True,
        }  # fmt: skip
        patient = c.post("/api/patients", headers=csrf, json=body)
        patient.raise_for_status()
        c.post("/api/device/connect", headers=csrf, json={"device": "simulated"}).raise_for_status()
        c.post("/api/sim/behaviour", headers=csrf, json={"behaviour": "compliant"}).raise_for_status()
        time.sleep(2.0)  # a fault the start-up left (the seated shank's first reading) shows by now
        status = c.get("/api/device/status").json()
        if status.get("fault"):
            c.post("/api/device/reset-fault", headers=csrf).raise_for_status()
        return int(patient.json()["id"])


def test_assess_accept_the_proposed_schedule_and_see_progress(stack_console: Any) -> None:
    console = stack_console
    page = console.page
    patient_id = _prepare(console.backend.base_url)
    console.sign_in("clinician")
    page.goto(f"/#/patients/{patient_id}")
    expect(page.get_by_role("heading", name="Assessments")).to_be_visible()
    expect(page.get_by_text("No assessment yet.")).to_be_visible()

    page.get_by_label("Assessment", exact=True).select_option("passive_stiffness")
    page.get_by_role("button", name="Run assessment").click()
    progress = page.get_by_test_id("assessment-progress")
    expect(progress).to_contain_text(re.compile("range of motion|enable ramp|starting"), timeout=20_000)
    console.shot("50-assessment-running")
    expect(progress).not_to_contain_text("failed", timeout=5_000)
    table = page.get_by_test_id("assessment-table")
    expect(table).to_be_visible(timeout=150_000)
    expect(progress).to_contain_text("succeeded")
    row = table.locator("tbody tr").first
    expect(row).to_contain_text(re.compile(r"\d+° to \d+°"))
    expect(row).to_contain_text("N·m/rad")

    row.get_by_role("button", name="Propose a schedule").click()
    proposal = page.get_by_test_id("proposal")
    expect(proposal).to_contain_text("CEP 2015 stance stiffness")
    expect(proposal).to_contain_text("passive stiffness")
    console.shot("51-assessment-proposal")
    page.get_by_label("Stiffness 0–60 %").fill("90")
    page.get_by_label("Name", exact=True).fill("Assessed schedule")
    page.get_by_role("button", name="Save as a new schedule").click()
    expect(page.get_by_text('Saved as "Assessed schedule", version 1.')).to_be_visible()
    expect(page.get_by_role("link", name="Assessed schedule")).to_be_visible()
    expect(page.get_by_test_id("assessment-progress-chart").locator("canvas")).to_be_visible()
    console.shot("52-assessment-progress")

    base = console.backend.base_url
    with httpx.Client(base_url=base, headers={"Origin": base}, timeout=15) as c:
        login = c.post("/api/auth/login", json={"username": "clinician", "password": DEMO_PASSWORD})
        login.raise_for_status()
        schedules = c.get(f"/api/patients/{patient_id}/schedules").json()
        saved = next(s for s in schedules if s["name"] == "Assessed schedule")
        assert saved["latest"]["phases"][0]["stiffness_nm_per_rad"] == 90.0
        held = {"behaviour": "held"}
        c.post(
            "/api/sim/behaviour", headers={"X-Genu-CSRF": login.json()["csrf_token"]}, json=held
        )  # as found
