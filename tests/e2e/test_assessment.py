"""A knee assessment from the patient page on the whole system (simulated EPOS, controller,
backend): run it with the simulated patient seated and relaxed, watch its progress, read its
figures, open the schedule proposed from it (capped at what the patient's torque limit holds),
lower its values further, save it as a new schedule, start a session on it with the knee where the
assessment left it, stand the patient up and walk with assist as needed adapting the support,
finish it, and see on the patient page's progress that session's support at its end beside the
assessment's figures."""

from __future__ import annotations

import re
import time
from typing import Any

import httpx
import pytest
from playwright.sync_api import expect

from tests.e2e.conftest import DEMO_PASSWORD, STACK_TORQUE_LIMIT_NM
from tests.e2e.plain_words import assert_plain, check_layout

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

SCHEDULE_NAME = "Assessed schedule"
#: The proposal is capped at what the patient's torque limit holds over the 56 deg of walking
#: (backend/schedule_proposal.py); the therapist lowers both phases further, since the simulated
#: walker's own swing adds to what the spring asks (docs/safety.md, Engaging the spring).
STANCE_K_NM_PER_RAD = 8.0
SWING_K_NM_PER_RAD = 3.0
#: The patient form's default, the shared stack's configured limit (the orthosis's design torque).
#: The simulated walker puts about 11 N m on the orthosis on this 8 / 3 schedule (8.2 with no
#: stiffness; `genu bench walk`, docs/safety.md): with the 10 N m default's 12 N m trip this walk
#: tripped standing up, in its first gait cycle (-12.01 N m, one CI run).
PATIENT_TORQUE_LIMIT_NM = STACK_TORQUE_LIMIT_NM
#: Walking with assist as needed until it changes a phase's support: only a steady gait cycle adapts
#: (a cycle within 10 % of the one before, controller/assist/assist_as_needed.py). One fresh-clone
#: run saw the first change in cycle 6, about 40 s after assist as needed started (from a standing
#: walker on the processes: cycle 3, 8.1 s); allowed three times over here.
ADAPT_TIMEOUT_MS = 120_000
#: The live screen (charts every frame, the 3D view) answers slowly on a loaded machine.
LIVE_TIMEOUT_MS = 45_000


class WalkerTripped(AssertionError):
    """The walk ended in a torque-limit protective stop before assist as needed had adapted."""


def _behaviour(base: str, behaviour: str) -> None:
    """The simulated patient's behaviour through the backend API (POST /api/sim/behaviour)."""
    with httpx.Client(base_url=base, headers={"Origin": base}, timeout=15) as c:
        r = c.post("/api/auth/login", json={"username": "clinician", "password": DEMO_PASSWORD})
        r.raise_for_status()
        headers = {"X-Genu-CSRF": r.json()["csrf_token"]}
        c.post("/api/sim/behaviour", headers=headers, json={"behaviour": behaviour}).raise_for_status()


def _leave_as_found(base: str) -> None:
    """Whatever the session came to: no session open, no fault latched, the patient's leg held."""
    with httpx.Client(base_url=base, headers={"Origin": base}, timeout=15) as c:
        r = c.post("/api/auth/login", json={"username": "clinician", "password": DEMO_PASSWORD})
        r.raise_for_status()
        csrf = {"X-Genu-CSRF": r.json()["csrf_token"]}
        for session in c.get("/api/sessions-open").json():
            c.post(f"/api/sessions/{session['id']}/stop", headers=csrf).raise_for_status()
        c.post("/api/sim/behaviour", headers=csrf, json={"behaviour": "held"}).raise_for_status()
        time.sleep(1.0)  # the held leg settles before the fault it may have left is reset
        if c.get("/api/device/status").json().get("fault"):
            c.post("/api/device/reset-fault", headers=csrf).raise_for_status()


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
            "knee_max_deg": 110.0, "torque_limit_nm": PATIENT_TORQUE_LIMIT_NM, "is_demo": True,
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
    # Capped at what the patient's limit holds.
    expect(proposal).to_contain_text(f"{PATIENT_TORQUE_LIMIT_NM:g} N m torque limit")
    console.shot("51-assessment-proposal")
    page.get_by_label("Stiffness 0–60 %").fill(f"{STANCE_K_NM_PER_RAD:g}")
    page.get_by_label("Stiffness 60–100 %").fill(f"{SWING_K_NM_PER_RAD:g}")
    page.get_by_label("Name", exact=True).fill(SCHEDULE_NAME)
    page.get_by_role("button", name="Save as a new schedule").click()
    expect(page.get_by_text(f'Saved as "{SCHEDULE_NAME}", version 1.')).to_be_visible()
    expect(page.get_by_role("link", name=SCHEDULE_NAME)).to_be_visible()
    expect(page.get_by_test_id("progress-range-chart").locator("canvas")).to_be_visible()
    console.shot("52-assessment-progress")

    page.set_default_timeout(LIVE_TIMEOUT_MS)
    try:
        session_id, held = _adaptive_session(console, patient_id)
        _end_of_session_support_in_progress(console, patient_id, session_id, held)
    finally:
        _leave_as_found(console.backend.base_url)  # the stack is shared with the next tests
        page.set_default_timeout(15_000)

    base = console.backend.base_url
    with httpx.Client(base_url=base, headers={"Origin": base}, timeout=15) as c:
        login = c.post("/api/auth/login", json={"username": "clinician", "password": DEMO_PASSWORD})
        login.raise_for_status()
        schedules = c.get(f"/api/patients/{patient_id}/schedules").json()
        saved = next(s for s in schedules if s["name"] == SCHEDULE_NAME)
        assert [p["stiffness_nm_per_rad"] for p in saved["latest"]["phases"]] == [
            STANCE_K_NM_PER_RAD,
            SWING_K_NM_PER_RAD,
        ]
        check = c.get(f"/api/schedule-versions/{saved['latest']['id']}/torque-check").json()
        assert check["holds"] is True, check  # the patient's limit holds the edited schedule
        progress = c.get(f"/api/patients/{patient_id}/progress").json()
        assert [s["session_id"] for s in progress["sessions"]] == [session_id]
        assert progress["sessions"][0]["assist_as_needed"] is True


def _assist_status(console: Any, session_id: int) -> dict[str, Any]:
    base = console.backend.base_url
    with httpx.Client(base_url=base, headers={"Origin": base}, timeout=15) as c:
        c.post(
            "/api/auth/login", json={"username": "clinician", "password": DEMO_PASSWORD}
        ).raise_for_status()
        status: dict[str, Any] = c.get(f"/api/sessions/{session_id}/assist").json()
        return status


def _support_shown(panel: Any, phases: int) -> list[float]:
    texts = [panel.get_by_test_id(f"assist-support-{i}").inner_text() for i in range(phases)]
    return [float(re.sub(r"[^\d.\-]", "", t)) for t in texts]


def _adaptive_session(console: Any, patient_id: int) -> tuple[int, list[float]]:
    """A variable-impedance session on the saved schedule with assist as needed while the
    simulated patient walks; the support is held (frozen), then the session finished. Returns the
    session and the support per phase the panel showed when it was held."""
    page = console.page
    page.get_by_role("link", name="Start a session").click()
    page.get_by_label("Mode").select_option("variable_impedance")
    expect(page.get_by_label("Stiffness schedule")).to_contain_text(f"{SCHEDULE_NAME} (version 1)")
    # The simulated walker keeps its own 3.0 s cycle, not the reference's 2.2 s: the patient leads
    # (the gait progress estimated from the knee), as the assist-as-needed integration tests walk.
    page.get_by_role("radiogroup", name="Pace").get_by_role(
        "radio", name=re.compile("The patient leads")
    ).check()
    page.get_by_role("button", name="Prepare session").click()
    state = page.get_by_test_id("session-state")
    expect(state).to_have_attribute("data-state", "created")
    page.get_by_role("button", name="Start", exact=True).click()
    expect(state).to_have_attribute("data-state", "running", timeout=LIVE_TIMEOUT_MS)
    session_id = int(page.url.split("/sessions/")[1].split("/")[0])
    # The seated patient stands up and walks once the orthosis runs (not unpowered); the spring
    # takes its reference from the seated knee into the gait (controller/control/engagement.py).
    _behaviour(console.backend.base_url, "walker")

    panel = page.get_by_test_id("assist-panel")
    phases = panel.locator("tbody tr").count()
    scheduled = _support_shown(panel, phases)  # the schedule's, before assist as needed starts
    assert scheduled[0] == STANCE_K_NM_PER_RAD, scheduled
    # From the keyboard: the side column's cards above the panel change height as the live read-outs
    # update, so the panel's buttons are seldom still for the two frames a pointer click waits for.
    start = panel.get_by_role("button", name="Start assist as needed")
    expect(start).to_be_enabled(timeout=LIVE_TIMEOUT_MS)
    start.press("Enter", timeout=LIVE_TIMEOUT_MS)
    expect(panel).to_contain_text("Assist as needed started.", timeout=LIVE_TIMEOUT_MS)
    # Walk until assist as needed has changed a phase's support (a heel strike ends the first, partial
    # gait cycle; the next one's end is the first change), read off the panel's 1 s poll.
    try:
        page.wait_for_function(
            """([a, b]) => {
              const shown = (i) => document.querySelector(`[data-testid=assist-support-${i}]`)?.textContent;
              return shown(0) !== a || shown(1) !== b;
            }""",
            arg=[panel.get_by_test_id(f"assist-support-{i}").inner_text() for i in range(2)],
            timeout=ADAPT_TIMEOUT_MS,
        )
    except Exception as exc:
        stops = page.locator(".live .stop-banner, .live .notice-error").all_inner_texts()
        if any("torque_limit" in s for s in stops):
            raise WalkerTripped(f"{_assist_status(console, session_id)}; {stops}") from exc
        raise AssertionError(f"no support changed: {_assist_status(console, session_id)}; {stops}") from exc
    expect(state).to_have_attribute("data-state", "running")
    panel.get_by_role("button", name="Freeze").press("Enter", timeout=LIVE_TIMEOUT_MS)
    expect(panel).to_contain_text("Support held where it is.", timeout=LIVE_TIMEOUT_MS)
    page.wait_for_timeout(1500)  # the panel's next poll (1 s) shows the held values
    held = _support_shown(panel, phases)
    assert held != scheduled, (held, _assist_status(console, session_id))
    console.shot("53-assessment-adaptive-session")
    # A gait cycle on the held support, so that every phase has passed on it in the recording.
    page.wait_for_timeout(3000)
    page.get_by_role("button", name="Finish").click(timeout=LIVE_TIMEOUT_MS)
    page.get_by_role("dialog", name="Finish the session?").get_by_role(
        "button", name="Finish session"
    ).click()
    expect(state).to_have_attribute("data-state", "stopped", timeout=LIVE_TIMEOUT_MS)
    return session_id, held


def _end_of_session_support_in_progress(
    console: Any, patient_id: int, session_id: int, held: list[float]
) -> None:
    """The patient page's progress: the session by date with each phase's support at its end (from
    the recording) as the panel showed it held, and the support chart across dates."""
    page = console.page
    page.goto(f"/#/patients/{patient_id}")
    row = page.get_by_test_id("progress-table").locator(
        "tbody tr", has=page.locator(f'a[href="#/sessions/{session_id}"]')
    )
    expect(row).to_contain_text("Assist as needed")
    text = row.locator("td").last.inner_text()
    shown = [float(k) for k in re.findall(r": (-?\d+) N·m/rad", text)]
    assert len(shown) == len(held), (text, held)
    assert all(abs(a - b) <= 0.6 for a, b in zip(shown, held, strict=True)), (text, held)
    expect(page.get_by_test_id("progress-support-chart").locator("canvas")).to_be_visible()
    expect(page.get_by_test_id("progress-support-chart")).to_contain_text("at session end")
    assert_plain(page, "patient progress")
    check_layout(page, "patient-progress")
    console.shot("54-assessment-progress-after-session")
