"""A whole therapy session in a real browser, as a therapist runs it on the simulated orthosis with
the console's defaults: sign in, create the patient with the form's defaults, write the stiffness
schedule, connect, centre the backlash, run variable impedance with a walking patient for 20 s with
the 3D view shown, change the stiffness live, switch to transparent, press STOP over an open
dialog, reset the fault, continue in a new session, a drive fault there and a resume in place,
a pause and a resume pressed at once (held back until the orthosis is at rest), back to the live
session from the session form and from the review, finish, review to the replay slider's end and
export, pseudonymised and named. Asserts on what the screen shows (never developer language,
tests/e2e/plain_words.py; every control reached by Tab on the live, stop and review screens) and
on the exported files; the screenshots go to test-artifacts/e2e/, the live, stop and review
screens at the three screen sizes to docs/img/. Shared steps: tests/e2e/console_steps.py."""

from __future__ import annotations

import csv
import io
import json
import os
import re
import shutil
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import ezc3d
import pyarrow.parquet as pq
import pytest
from playwright.sync_api import Error as PlaywrightError
from playwright.sync_api import expect
from pypdf import PdfReader

from tests.e2e.conftest import STACK_TORQUE_LIMIT_NM
from tests.e2e.console_steps import (
    HELD_BACK_WATCH,
    controller_faults,
    download_all,
    fact,
    number,
    replay_to_the_end,
    reset_earlier_fault,
    session_events,
    set_behaviour,
    sim_fault,
    start_and_wait_running,
    torque_feel_said,
)
from tests.e2e.keyboard import tab_through
from tests.e2e.plain_words import assert_plain, check_layout, check_view_chrome, developer_words

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

#: CEP 2015 sec. 5.2 varies stiffness between stance (100) and swing (25 N·m/rad); this patient gets
#: a gentle 6 / 2 N·m/rad. The walker's first gait cycles put about 10.5 N·m on the orthosis with it
#: (8 / 3: 11.0; `genu bench walk`, docs/safety.md), against the 18 N·m trip of the stack's 15 N·m limit. The
#: read-outs show whole N·m/rad, so the live change's share of each phase is whole too.
STANCE_K_NM_PER_RAD = 6.0
SWING_K_NM_PER_RAD = 2.0
SCHEDULE_NAME = "Stance 6 / swing 2"
#: The simulated treadmill walker's gait cycle (CEP 2015 Fig. 18: 3 s), not the reference's 2.2 s.
WALKER_CYCLE_S = 3.0
#: The live stiffness change, percent of the schedule, made this long into the walk and once the
#: read-outs have shown both of the schedule's stiffnesses (three gait cycles on a quiet machine) ...
SCALE_PERCENT = 50
SCALE_AT_S = 10.0
#: ... but no later than this: a page that has not shown both by then fails the check of them.
SCALE_BY_S = 60.0
#: ... and the walk goes on for three more cycles after the console confirmed the change.
AFTER_SCALE_S = 3 * WALKER_CYCLE_S
#: The walking time, at the least (a loaded machine makes the change later into the walk).
WALK_S = SCALE_AT_S + AFTER_SCALE_S
#: The patient form's default, the stack's configured torque limit; it trips at 1.2 times that.
PATIENT_TORQUE_LIMIT_NM = STACK_TORQUE_LIMIT_NM
TRIP_NM = 1.2 * PATIENT_TORQUE_LIMIT_NM
#: The README's picture of a live session, replaced by every run of this test.
README_SHOT = Path(__file__).resolve().parents[2] / "docs" / "img" / "console-live-session.png"


@dataclass
class Watched:
    """What the live screen showed while the patient walked."""

    knee_deg: list[float] = field(default_factory=list)
    torque_nm: list[float] = field(default_factory=list)
    phases: set[str] = field(default_factory=set)
    stiffness: set[float] = field(default_factory=set)
    #: Stiffness read-outs from a gait cycle after the live change to SCALE_PERCENT of the schedule.
    scaled_stiffness: set[float] = field(default_factory=set)
    walked_s: float = 0.0
    #: Of which after the console confirmed the live change.
    scaled_s: float = 0.0
    #: The fault that ended the walk before WALK_S, as the screen showed it ("" when none did).
    cut_short: str = ""
    #: What the assist panel said of the patient's pace, as the walk began and at each change.
    pace: list[str] = field(default_factory=list)


def _create_patient(console: Any, record: str) -> int:
    page = console.page
    page.get_by_role("link", name="New patient").click()
    expect(page.get_by_role("heading", name="New patient")).to_be_visible()
    page.get_by_label("Record number").fill(record)
    page.get_by_label("First name").fill("Wanda")
    page.get_by_label("Last name").fill("Walker")
    page.get_by_label("Birth date").fill("1968-09-21")
    page.get_by_label("Body mass").fill("72")
    page.get_by_label("Height").fill("1.74")
    page.get_by_label("Diagnosis").fill("Incomplete spinal cord injury")
    # The safety limits stay as the form offers them: the orthosis's configured torque limit.
    expect(page.get_by_label("Torque limit")).to_have_value(f"{PATIENT_TORQUE_LIMIT_NM:g}")
    page.get_by_role("button", name="Save patient").click()
    expect(page.get_by_role("heading", name=re.compile("Walker, Wanda"))).to_be_visible()
    expect(page.locator("main")).to_contain_text(f"{PATIENT_TORQUE_LIMIT_NM:.1f} N·m")
    assert_plain(page, "patient")
    console.shot("20-therapy-patient")
    return int(page.url.split("/patients/")[1].split("?")[0])


def _write_schedule(console: Any) -> None:
    """Table and chart edits, the editor's own check at the field, then the server's 422 at the
    field (an empty name), then a good save."""
    page = console.page
    page.get_by_role("link", name="New schedule").click()
    expect(page.get_by_role("heading", name="New stiffness schedule")).to_be_visible()
    create = page.get_by_role("button", name="Create schedule")
    stance = page.get_by_label("Stiffness, phase 1")
    stance.fill("200")  # above the 150 N·m/rad limit
    cell = page.locator("td.has-error", has=stance)
    expect(cell.locator(".field-error")).to_contain_text("between 0 and 150")
    expect(create).to_be_disabled()
    stance.fill(f"{STANCE_K_NM_PER_RAD:g}")
    expect(cell).to_have_count(0)
    # Swing stiffness on the chart: the phase-2 handle, moved by the arrow keys from 25 N·m/rad.
    handle = page.get_by_test_id("k-handle-1")
    handle.focus()
    steps = round(SWING_K_NM_PER_RAD - 25.0)
    for _ in range(abs(steps)):
        page.keyboard.press("ArrowUp" if steps > 0 else "ArrowDown")
    expect(page.get_by_label("Stiffness, phase 2")).to_have_value(f"{SWING_K_NM_PER_RAD:g}")
    # The name is checked by the server only: its message must land at the Name field.
    page.get_by_label("Name").fill("")
    with page.expect_response(lambda r: r.url.endswith("/schedules") and r.request.method == "POST") as sent:
        create.click()
    assert sent.value.status == 422, sent.value.text()
    name_field = page.locator(".field.has-error", has=page.get_by_label("Name"))
    expect(name_field.locator(".field-error")).to_have_text("Please fill this in.")
    console.shot("21-therapy-schedule-server-error")
    page.get_by_label("Name").fill(SCHEDULE_NAME)
    create.click()
    expect(page.get_by_role("heading", name=f"Schedule: {SCHEDULE_NAME}")).to_be_visible()
    expect(page.get_by_label("Stiffness, phase 1")).to_have_value(f"{STANCE_K_NM_PER_RAD:g}")
    expect(page.get_by_label("Stiffness, phase 2")).to_have_value(f"{SWING_K_NM_PER_RAD:g}")
    assert_plain(page, "schedule")
    console.shot("22-therapy-schedule-saved")


def _connect_and_calibrate(console: Any) -> None:
    page = console.page
    page.get_by_role("link", name="Device", exact=True).click()
    page.get_by_role("button", name="Connect simulated").click()
    expect(page.get_by_test_id("drive-state")).not_to_have_text("—", timeout=20_000)
    expect(page.get_by_text(re.compile(r"Running at \d+ Hz"))).to_be_visible()
    reset_earlier_fault(page)
    # Every percentage the progress bar shows, recorded by the page itself (no polling from here).
    page.evaluate(
        """() => { window.__calPercents = [];
          new MutationObserver(() => {
            const e = document.querySelector('[data-testid=calibration-percent]');
            const t = e ? e.textContent : null;
            const seen = window.__calPercents;
            if (t && seen[seen.length - 1] !== t) seen.push(t);
          }).observe(document.body, { subtree: true, childList: true, characterData: true }); }"""
    )
    page.get_by_role("button", name="Centre backlash").click()
    expect(page.get_by_test_id("calibration-progress")).to_be_visible()
    # The procedure asks for the knee to be free; on the simulator the simulated leg relaxes.
    fixture = page.get_by_test_id("calibration-fixture")
    expect(fixture).to_contain_text("Free the knee")
    console.shot("23-therapy-calibration-fixture")
    fixture.get_by_role("button", name=re.compile("The knee is free")).click()
    expect(fixture).to_have_count(0)
    result = page.get_by_test_id("calibration-result")
    expect(result).to_be_visible(timeout=60_000)
    expect(page.get_by_test_id("calibration-progress")).to_have_count(0)
    text = result.inner_text()
    m = re.search(r"± (\d+\.\d+) rad, motor centre (-?\d+) counts", text)
    assert m, text
    # CEP 2015 sec. 3.1: the worm gear's play is ± 0.0044 rad; one output count is 2π/2000 rad.
    assert 0.002 <= float(m.group(1)) <= 0.008, text
    percents = [float(p.rstrip("%")) for p in page.evaluate("window.__calPercents")]
    # The bar moved through the procedure's steps (polled, so a step can be seen twice or skipped).
    assert len(set(percents)) >= 3 and max(percents) >= 75, percents
    expect(page.get_by_test_id("calibration")).to_contain_text("Yes")
    assert_plain(page, "device")
    console.shot("24-therapy-calibrated")


#: The pace choices of the session form, in the therapist's words.
ORTHOSIS_LEADS = "The orthosis leads"
PATIENT_LEADS = "The patient leads"


def _prepare_and_start(console: Any, patient_id: int, *, patient_leads: bool = False) -> int:
    """A variable-impedance session with the schedule; `patient_leads`: the walker sets the pace
    (gait progress estimated from the knee) instead of following the reference's clock."""
    page = console.page
    page.goto(f"/#/patients/{patient_id}")
    page.get_by_role("link", name="Start a session").click()
    expect(page.get_by_role("heading", name="New session")).to_be_visible()
    page.get_by_label("Mode").select_option("variable_impedance")
    expect(page.get_by_label("Stiffness schedule")).to_contain_text(f"{SCHEDULE_NAME} (version 1)")
    pace = page.get_by_role("radiogroup", name="Pace")
    expect(pace.get_by_role("radio", name=re.compile(ORTHOSIS_LEADS))).to_be_checked()  # the paper's default
    if patient_leads:
        pace.get_by_role("radio", name=re.compile(PATIENT_LEADS)).check()
        expect(pace.get_by_role("radio", name=re.compile(ORTHOSIS_LEADS))).not_to_be_checked()
    page.get_by_role("button", name="Prepare session").click()
    expect(page.get_by_role("heading", name=re.compile("Variable impedance"))).to_be_visible()
    expect(page.get_by_test_id("session-state")).to_have_attribute("data-state", "created")
    start_and_wait_running(page)
    return int(page.url.split("/sessions/")[1].split("/")[0])


#: Records every value the live read-outs show, as the page writes it (window.__readouts: [page time
#: in ms, label, text], oldest first), and what the assist panel says of the patient's pace ("Pace",
#: its text when the watch starts, then each change).
READOUTS_WATCH = """() => { const seen = window.__readouts = [];
  const labels = new Set(['Knee angle', 'Measured torque', 'Gait phase', 'Stiffness']);
  const pace = () => document.querySelector('[data-testid=assist-pace]');
  if (pace()) seen.push([performance.now(), 'Pace', pace().textContent.trim()]);
  new MutationObserver((records) => {
    for (const r of records) {
      const value = r.target.nodeType === 1 ? r.target : r.target.parentElement;
      if (value && value.closest('[data-testid=assist-pace]')) {
        seen.push([performance.now(), 'Pace', pace()?.textContent.trim() ?? '']);
        continue;
      }
      if (!value || !value.classList.contains('stat-value')) continue;
      const label = value.closest('.stat')?.querySelector('.stat-label')?.textContent;
      if (labels.has(label)) seen.push([performance.now(), label, value.textContent.trim()]);
    }
  }).observe(document.body, { subtree: true, childList: true, characterData: true }); }"""


def _walk(console: Any, session_id: int) -> Watched:
    """The patient starts to walk once the orthosis runs (a walker on the unpowered orthosis loads
    it beyond its torque limit); WALK_S of walking, every value the read-outs show recorded by the
    page, while the session must stay running and the 3D view shown (looked at once a second).
    `session_id` is the session on screen."""
    page = console.page
    # Through the API the trainee screen uses (that screen has its own test): opening another
    # screen or tab here stalls the live screen's heartbeat on a loaded machine (console_lost).
    # Standing, the patient's pace is not found: the spring waits (frontend/src/screens/AssistPanel.tsx).
    expect(page.get_by_test_id("assist-pace")).to_contain_text("Finding the patient's pace", timeout=10_000)
    set_behaviour(console, "walker")
    seen = Watched()
    knee = page.locator(".stat", has_text="Knee angle").locator(".stat-value")
    expect(knee).to_have_text(re.compile(r"^-?\d+\.\d°$"), timeout=20_000)
    view = page.locator("iframe.viser")
    expect(view).to_be_visible()
    # None of the viewer's developer chrome. The viewer's first load (its scripts, software WebGL's
    # shaders) can hold the page's main thread for seconds on a loaded machine.
    check_view_chrome(view.element_handle(timeout=45_000).content_frame())
    # The header names the simulated patient.
    expect(page.get_by_test_id("sim-patient")).to_contain_text("walking", timeout=10_000)
    page.evaluate(READOUTS_WATCH)
    started = time.monotonic()
    shot_taken = False
    scaled_ms: tuple[float, float] | None = None  # page times of the live change's click and confirmation
    scaled_at = 0.0
    while True:  # the last look is AFTER_SCALE_S after the change or later: the whole walk is checked
        elapsed = time.monotonic() - started
        state = page.get_by_test_id("session-state").get_attribute("data-state")
        faults = page.locator(".live .stop-banner, .live .notice-error").all_inner_texts()
        seen.walked_s = elapsed
        seen.scaled_s = 0.0 if scaled_ms is None else time.monotonic() - scaled_at
        if state != "running" or faults:
            seen.cut_short = f"after {elapsed:.1f} s of walking: session {state}, {faults}"
            break
        if seen.scaled_s >= AFTER_SCALE_S:
            break
        assert view.is_visible(), f"the 3D view went away after {elapsed:.1f} s of walking"
        if not shot_taken and elapsed > 8:  # a few gait cycles on the charts
            shot_taken = True
            shutil.copyfile(console.shot("25-therapy-walking"), README_SHOT)
        if scaled_ms is None and elapsed > SCALE_AT_S and (_both_shown(page) or elapsed > SCALE_BY_S):
            scaled_ms, scaled_at = _scale_stiffness(page), time.monotonic()
        page.wait_for_timeout(1000)  # the interval of these looks, not a wait for a state
    _read_back(page, seen, scaled_ms)
    # Every chart drew frames the whole time.
    frames = page.evaluate(
        "[...document.querySelectorAll('[data-testid^=chart-] > div')]"
        ".map(e => Number(e.dataset.frames || 0))"
    )
    assert frames and min(frames) > 5 * seen.walked_s, frames  # 5 frames/s at the very least
    if not seen.cut_short:
        assert_plain(page, "live session")
        check_layout(page, "live")
        _switch_to_transparent(page)
    return seen


def _both_shown(page: Any) -> bool:
    """Whether the stiffness read-out has shown both of the schedule's stiffnesses so far."""
    shown = page.evaluate("[...new Set(window.__readouts.filter(r => r[1] === 'Stiffness').map(r => r[2]))]")
    values = {number(text, "N·m/rad") for text in shown}
    return {STANCE_K_NM_PER_RAD, SWING_K_NM_PER_RAD} <= values


def _read_back(page: Any, seen: Watched, scaled_ms: tuple[float, float] | None) -> None:
    """What the read-outs showed over the walk, from the page's record: the stiffness shown before
    the live change was sent, and from a gait cycle after the console confirmed it (none between)."""
    clicked_ms, after_ms = (
        (None, None) if scaled_ms is None else (scaled_ms[0], scaled_ms[1] + 1000 * WALKER_CYCLE_S)
    )
    for t_ms, label, text in page.evaluate("window.__readouts"):
        if label == "Knee angle":
            seen.knee_deg.append(number(text, "°"))
        elif label == "Measured torque":
            seen.torque_nm.append(number(text, "N·m"))
        elif label == "Gait phase":
            seen.phases.add(text)
        elif label == "Pace":
            seen.pace.append(text)
        elif clicked_ms is None or t_ms < clicked_ms:
            seen.stiffness.add(number(text, "N·m/rad"))
        elif after_ms is not None and t_ms >= after_ms:
            seen.scaled_stiffness.add(number(text, "N·m/rad"))


def _scale_stiffness(page: Any) -> tuple[float, float]:
    """The live stiffness change of a variable-impedance session: a percentage of the schedule.
    Returns the page times (ms) just before it was sent and when the console confirmed it."""
    controls = page.get_by_test_id("live-controls")
    controls.get_by_label("Stiffness, percent of the schedule").fill(str(SCALE_PERCENT))
    clicked_ms = float(page.evaluate("performance.now()"))
    controls.get_by_role("button", name="Apply stiffness").click()
    expect(controls.get_by_test_id("live-controls-message")).to_have_text(
        f"Stiffness now {SCALE_PERCENT} % of the schedule."
    )
    return clicked_ms, float(page.evaluate("performance.now()"))


def _switch_to_transparent(page: Any) -> None:
    """The mode changes during the session: transparent, then the way back is offered."""
    controls = page.get_by_test_id("live-controls")
    controls.get_by_role("button", name="Switch to transparent").click()
    expect(controls.get_by_test_id("live-controls-message")).to_contain_text("Now transparent")
    expect(controls.get_by_role("button", name=re.compile("^Back to Variable impedance"))).to_be_visible()
    # What the walker feels of transparent mode is said, from the torque the controller measures.
    torque_feel_said(page, controls, "Transparent mode still resists")


def _check_walking(seen: Watched) -> None:
    if seen.cut_short and seen.walked_s < 5:
        return  # under two gait cycles of 2.2 s: nothing to judge; the cut is judged at the end
    assert max(seen.knee_deg) - min(seen.knee_deg) > 15, seen.knee_deg  # a walking knee flexes
    assert min(seen.knee_deg) > -5 and max(seen.knee_deg) < 95, seen.knee_deg  # within the patient's limits
    # Up to the trip level; the read-out (10 Hz) may show the sample that tripped, not beyond.
    assert max(abs(t) for t in seen.torque_nm) <= TRIP_NM + 1.0, seen.torque_nm
    assert len(seen.phases - {"Not walking"}) >= 3, seen.phases
    assert {STANCE_K_NM_PER_RAD, SWING_K_NM_PER_RAD} <= seen.stiffness, (
        f"stiffness shown {seen.stiffness}, phases {seen.phases}, "
        f"{len(seen.knee_deg)} knee read-outs in {seen.walked_s:.1f} s"
    )
    assert all(SWING_K_NM_PER_RAD <= k <= STANCE_K_NM_PER_RAD for k in seen.stiffness), seen.stiffness
    # Both stiffnesses shown, the spring has followed the walk, and the panel said so (it may say
    # it is finding the pace again if the walker falters). A walk cut short is judged at the end.
    print(f"the assist panel on the patient's pace: {seen.pace}")
    if not seen.cut_short:
        assert FOLLOWING_PACE in seen.pace, seen.pace
    if seen.scaled_s >= AFTER_SCALE_S:  # the change has had a few gait cycles to show
        # A gait cycle on, every phase at the change's share of the schedule: stance at most.
        scaled = SCALE_PERCENT / 100 * STANCE_K_NM_PER_RAD
        assert seen.scaled_stiffness and max(seen.scaled_stiffness) <= scaled + 1e-9, seen.scaled_stiffness


FOLLOWING_PACE = "Following the patient's pace."

#: The console sends the stop over HTTP and over the live socket; whichever arrives first gives the
#: reason (frontend/src/components/EmergencyStop.tsx, backend/live.py).
CONSOLE_STOP = re.compile(r"[Ee]mergency stop (pressed on|from) the console")


def _emergency_stop_and_reset(console: Any, earlier_fault: bool) -> str:
    """STOP, clicked while the Finish dialog is open, stops; one banner says what happened in plain
    words, the charts hold, the reset asks first from that banner; after it "Stopped" clears.
    With `earlier_fault` (the walk ended in a fault) that fault is the one latched, and a stop the
    controller did not confirm is returned (the console must then say so) rather than failed on."""
    page = console.page
    code = re.compile(r"\w+") if earlier_fault else re.compile("emergency_stop")
    page.get_by_role("button", name="Finish").click()
    finish = page.get_by_role("dialog", name="Finish the session?")
    expect(finish).to_be_visible()
    with page.expect_response(lambda r: r.url.endswith("/api/device/estop")) as stopped:
        page.get_by_test_id("estop").click()  # over the open dialog
    unconfirmed = "" if stopped.value.ok else f"stop not confirmed ({stopped.value.text()})"
    assert not unconfirmed or earlier_fault, unconfirmed
    finish.get_by_role("button", name="Cancel").click()
    shown_state = "Stop NOT confirmed — use the hardware stop" if unconfirmed else "Stopped"
    expect(page.locator(".estop-state")).to_have_text(shown_state)
    expect(page.get_by_test_id("session-state")).to_have_attribute("data-state", "aborted")
    banner = page.locator(".live .stop-banner")
    expect(banner).to_have_count(1)  # one banner, never a stack of them
    expect(banner.get_by_test_id("fault-detail")).to_contain_text(code)
    if not earlier_fault:
        expect(banner.get_by_test_id("fault-cause")).to_have_text("STOP was pressed")
        expect(banner).to_contain_text("when the patient is safe, Reset")
        expect(banner.get_by_test_id("fault-detail")).to_contain_text(CONSOLE_STOP)
    for chart in page.locator(".live-chart figcaption").all():
        expect(chart).to_contain_text("held at the stop")
    # The stopped orthosis holds against the walking leg: the banner says so with the torque.
    torque_feel_said(page, banner, "The stopped orthosis holds the knee")
    for name in ("Start", "Pause", "Finish"):
        expect(page.get_by_role("button", name=name, exact=True)).to_be_disabled()
    assert_plain(page, "stop")
    console.shot("26-therapy-emergency-stop")
    check_layout(page, "stop")
    tab_through(page, "the stop screen")  # the banner's Reset among them
    # The patient stops walking and relaxes before the therapist resets the drive.
    set_behaviour(console, "compliant")
    # The reset asks first; cancelling sends nothing and keeps the fault.
    banner.get_by_role("button", name="Reset fault…").click()
    dialog = page.get_by_role("dialog", name="Reset the fault?")
    expect(dialog).to_be_visible()
    expect(dialog.get_by_test_id("fault-detail")).to_contain_text(code)
    assert_plain(page, "reset confirmation")
    console.shot("27-therapy-reset-confirmation")
    sent: list[str] = []
    page.on("request", lambda r: sent.append(r.url) if r.url.endswith("/reset-fault") else None)
    dialog.get_by_role("button", name="Cancel").click()
    expect(dialog).to_be_hidden()
    expect(banner.get_by_test_id("fault-cause")).to_be_visible()
    assert not sent, sent
    for _ in range(3 if earlier_fault else 1):  # the stop may have latched after the earlier fault
        banner.get_by_role("button", name="Reset fault…").click()
        with page.expect_response(lambda r: r.url.endswith("/api/device/reset-fault")) as reset:
            dialog.get_by_role("button", name="Reset fault").click()
        assert reset.value.status == 200, reset.value.text()
        try:
            expect(banner.get_by_test_id("fault-cause")).to_have_count(0, timeout=5_000)
            break
        except AssertionError:
            continue
    expect(banner.get_by_test_id("fault-cause")).to_have_count(0)
    expect(page.locator(".estop-state")).to_have_text("")  # "Stopped" clears with the reset
    expect(banner).to_contain_text("STOP ended this session")
    console.shot("28-therapy-reset")
    return unconfirmed


def _continue_and_finish(console: Any) -> int:
    """After the reset the therapy goes on in a new session with one click; the therapist finishes
    it, confirming first. Returns the new session's id."""
    page = console.page
    set_behaviour(console, "walker")
    before = page.url
    page.locator(".live .stop-banner").get_by_role("button", name="Continue in a new session").click()
    page.wait_for_url(lambda url: url != before and url.endswith("/live"))
    state = page.get_by_test_id("session-state")
    expect(state).to_have_attribute("data-state", "running", timeout=20_000)
    expect(page.locator(".live .stop-banner")).to_have_count(0)
    knee = page.locator(".stat", has_text="Knee angle").locator(".stat-value")
    expect(knee).to_have_text(re.compile(r"^-?\d+\.\d°$"))
    _protective_stop_and_resume_in_place(console)
    _pause_and_resume_in_place(console)
    _back_to_the_live_session(console)
    tab_through(page, "the live session")  # the live controls, the note, the 3D view as one stop
    page.get_by_role("button", name="Finish").click()
    confirm = page.get_by_role("dialog", name="Finish the session?")
    confirm.get_by_role("button", name="Finish session").click()
    expect(state).to_have_attribute("data-state", "stopped")
    expect(page.get_by_test_id("session-ended")).to_contain_text("finished")
    expect(page.get_by_role("button", name="Start", exact=True)).to_be_disabled()
    assert_plain(page, "finished session")
    console.shot("29-therapy-finished")
    return int(page.url.split("/sessions/")[1].split("/")[0])


def _pause_and_resume_in_place(console: Any) -> None:
    """Pause holds the therapy in its session (the patient stands still meanwhile); Resume carries
    it on in the same session; both are sent to the controller and recorded."""
    page = console.page
    here = page.url
    session_id = int(here.split("/sessions/")[1].split("/")[0])
    state = page.get_by_test_id("session-state")
    set_behaviour(console, "compliant")
    # What the screen showed of Resume from the Pause on, recorded by the page itself.
    page.evaluate(HELD_BACK_WATCH)
    page.get_by_role("button", name="Pause", exact=True).click()
    expect(state).to_have_attribute("data-state", "paused")
    expect(page.get_by_role("button", name="Pause", exact=True)).to_be_disabled()
    assert_plain(page, "paused session")
    # Resume pressed at once, as a therapist would: the pause ramps the torque down first, and the
    # console holds Resume back ("Coming to rest…") until the orthosis reports it stopped (the
    # controller refuses an enable while it is stopping). The click waits for the button.
    with page.expect_response(lambda r: r.url.endswith("/start") and r.request.method == "POST") as resumed:
        page.get_by_role("button", name="Resume", exact=True).click()
    assert resumed.value.status == 200, resumed.value.text()
    assert page.evaluate("window.__heldBack") == ["Coming to rest…"], page.evaluate("window.__heldBack")
    expect(state).to_have_attribute("data-state", "running")
    assert page.url == here
    set_behaviour(console, "walker")
    kinds = session_events(console, session_id)
    assert "pause" in kinds and "resume" in kinds[kinds.index("pause") :], kinds


def _back_to_the_live_session(console: Any) -> None:
    """While a session runs, the session form and the session's review each lead back to its live
    screen with one click (the live connection and its heartbeat stay with the page meanwhile)."""
    page = console.page
    here = page.url
    page.get_by_role("link", name="Live session", exact=True).click()
    expect(page.get_by_role("heading", name="New session")).to_be_visible()
    page.get_by_role("link", name="Back to the live session").click()
    page.wait_for_url(here)
    page.get_by_role("link", name="Review", exact=True).click()
    expect(page.get_by_role("heading", name=re.compile("Session review"))).to_be_visible()
    assert_plain(page, "review of a running session")
    page.get_by_role("link", name="Back to the live session").click()
    page.wait_for_url(here)
    expect(page.get_by_test_id("session-state")).to_have_attribute("data-state", "running")


def _protective_stop_and_resume_in_place(console: Any) -> None:
    """The drive faults while the patient walks (a motor over-current, injected into the simulated
    drive): the session stays open, one banner names the fault; once it is cleared and reset, the
    therapy resumes in place, in the same session, with one click."""
    page = console.page
    here = page.url
    state = page.get_by_test_id("session-state")
    banner = page.locator(".live .stop-banner")
    sim_fault(console, "over_current", True)
    try:
        expect(banner.get_by_test_id("fault-cause")).to_have_text("The drive reported a fault of its own")
    finally:
        sim_fault(console, "over_current", False)
    expect(banner).to_have_count(1)
    expect(state).to_have_attribute("data-state", "running")  # the session is not ended by a fault
    assert_plain(page, "protective stop")
    console.shot("29a-therapy-protective-stop")
    set_behaviour(console, "compliant")
    confirm = page.get_by_role("dialog", name="Reset the fault?").get_by_role("button", name="Reset fault")
    for _ in range(3):  # the drive's own fault may need its EMCY to clear first
        banner.get_by_role("button", name="Reset fault…").click()
        with page.expect_response(lambda r: r.url.endswith("/api/device/reset-fault")) as reset:
            confirm.click()
        assert reset.value.status == 200, reset.value.text()
        try:
            expect(banner.get_by_test_id("fault-cause")).to_have_count(0, timeout=5_000)
            break
        except AssertionError:
            continue
    expect(banner).to_contain_text("The fault is reset; the orthosis is off")
    console.shot("29b-therapy-resume-offered")
    set_behaviour(console, "walker")
    with page.expect_response(lambda r: r.url.endswith("/start") and r.request.method == "POST") as resumed:
        banner.get_by_role("button", name="Resume in place").click()
    assert resumed.value.status == 200, resumed.value.text()
    expect(state).to_have_attribute("data-state", "running")
    expect(banner).to_have_count(0)
    expect(page.get_by_test_id("device-badge")).to_contain_text("enabled")
    assert page.url == here  # the same session, resumed where it was
    expect(page.locator(".stat", has_text="Knee angle").locator(".stat-value")).to_have_text(
        re.compile(r"^-?\d+\.\d°$")
    )


def _review(console: Any, session_id: int, watched: Watched) -> dict[str, str]:
    page = console.page
    page.goto(f"/#/sessions/{session_id}")
    expect(page.get_by_role("heading", name=re.compile(f"Session review #{session_id}"))).to_be_visible()
    session_card = page.locator(".card", has=page.get_by_role("heading", name="Session", exact=True))
    expect(session_card).to_contain_text("Variable impedance (schedule)")
    assert fact(page, session_card, "Pace") == f"{PATIENT_LEADS} (estimated from the knee)"
    assert fact(page, session_card, "State") == "Ended by STOP"
    metrics = page.get_by_test_id("metrics")
    expect(metrics).to_be_visible()
    shown = {term: fact(page, metrics, term) for term in ("Duration", "Gait cycles", "Mean stiffness")}
    shown["Samples"] = fact(page, session_card, "Samples")
    shown["Knee range of motion"] = fact(page, metrics, "Knee range of motion")
    events = page.locator(".events")
    expect(events).to_contain_text("Started")
    expect(events).to_contain_text("Emergency stop")
    expect(page.get_by_test_id("review-angle")).to_be_visible()
    expect(events).to_contain_text("Mode changed")
    expect(events).to_contain_text(f"Stiffness {SCALE_PERCENT} % of the schedule")
    replay_to_the_end(page)
    assert_plain(page, "review")
    console.shot("30-therapy-review")
    check_layout(page, "review")
    tab_through(page, "the review")  # the replay's slider and the exports among them
    m = re.fullmatch(r"(?:(\d+) min )?(\d+) s", shown["Duration"])
    assert m, shown
    seconds = 60 * int(m.group(1) or 0) + int(m.group(2))
    assert watched.walked_s - 1 <= seconds <= watched.walked_s + 60, (shown, watched.walked_s)
    # The simulated walker's own cycle is 3.0 s (controller/plant/patient.py WalkerParameters), which
    # the session follows (the patient leads). The walker falters and yields when its knee lags (it
    # then steps short, and the online gait estimate counts no cycle until it locks on again): the
    # review must show cycles counted, at least a third of the walker's (5 of 9 seen on a loaded
    # machine, 7 or more on a quiet one).
    assert int(shown["Gait cycles"]) >= max(1, int(watched.walked_s / WALKER_CYCLE_S) // 3), (
        shown,
        watched.walked_s,
    )
    mean_k = number(shown["Mean stiffness"], "N·m/rad")
    # Between the schedule's swing stiffness at the live scale and its stance stiffness.
    assert SCALE_PERCENT / 100 * SWING_K_NM_PER_RAD < mean_k < STANCE_K_NM_PER_RAD, shown
    rom = number(shown["Knee range of motion"].split(" (")[0], "°")
    assert rom >= max(watched.knee_deg) - min(watched.knee_deg) - 0.5, (shown, watched.knee_deg)
    return shown


def _check_exports(files: dict[str, Path], shown: dict[str, str], walked_s: float, *, switched: bool) -> None:
    samples = int(shown["Samples"])
    assert samples >= walked_s * 100, shown  # at least 100 Hz of samples over the walk
    rows = list(csv.DictReader(io.StringIO(files["CSV"].read_text())))
    assert len(rows) == samples
    knee = [float(r["knee_angle_rad [rad]"]) for r in rows]
    stiffness = [float(r["stiffness_nm_per_rad [N m/rad]"]) for r in rows]
    torque = [float(r["measured_torque_nm [N m]"]) for r in rows]
    seqs = [int(r["seq [1]"]) for r in rows]
    t_s = [float(r["t_s [s]"]) for r in rows]
    assert t_s[-1] - t_s[0] >= walked_s - 1
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    # Variable impedance until the first fault the controller recorded (the stop follows it); the
    # first samples may be transparent, before the mode is switched on.
    first_fault = next((i for i, r in enumerate(rows) if r["fault"]), len(rows))
    modes = [r["mode"] for r in rows[:first_fault]]
    assert set(modes) <= {"transparent", "variable_impedance"}, set(modes)
    assert modes.count("variable_impedance") >= 0.5 * len(modes), (len(modes), set(modes))
    if switched:  # the live switch to transparent reached the controller: the samples before the stop
        assert modes[-1] == "transparent", modes[-20:]
    # Range of motion as on the screen, from the raw angle (rad to degrees).
    rom_deg = (max(knee) - min(knee)) * 180 / 3.141592653589793
    assert rom_deg == pytest.approx(number(shown["Knee range of motion"].split(" (")[0], "°"), abs=0.1)
    low = SCALE_PERCENT / 100 * SWING_K_NM_PER_RAD  # after the live change
    assert all(low - 1e-9 <= k <= STANCE_K_NM_PER_RAD + 1e-9 for k in stiffness if k > 0)
    mean_k = sum(stiffness) / len(stiffness)
    assert mean_k == pytest.approx(number(shown["Mean stiffness"], "N·m/rad"), abs=1.0)
    # Within the trip level until that first fault.
    assert max((abs(t) for t in torque[:first_fault]), default=0.0) <= TRIP_NM

    table = pq.read_table(files["Parquet"])
    assert table.num_rows == samples
    assert table.column("seq").to_pylist() == seqs
    assert table.column("knee_angle_rad").to_pylist() == pytest.approx(knee, abs=1e-12)

    c3d_path = files["C3D"]
    assert c3d_path.suffix == ".c3d", c3d_path.name  # one part: under 65535 frames
    c3d = ezc3d.c3d(str(c3d_path))
    labels = c3d["parameters"]["ANALOG"]["LABELS"]["value"]
    assert "knee_angle_rad" in labels
    analogs = c3d["data"]["analogs"]
    assert analogs.shape[-1] == samples
    assert analogs[0, labels.index("knee_angle_rad"), :].tolist() == pytest.approx(knee, abs=1e-6)

    meta = json.loads(files["JSON"].read_text())
    text = json.dumps(meta)
    assert meta["pseudonymised"] is True
    for identity in ("Walker", "Wanda", "1968-09-21", "WALK-030"):
        assert identity not in text, identity
    assert any(e.get("kind") == "estop" for e in meta["events"]), meta["events"]
    assert meta["session"]["state"] == "aborted"
    assert meta["session"]["gait_timing"] == "online"
    assert meta["session"]["sample_count"] == samples
    assert meta["schedule_version"]["name"] == SCHEDULE_NAME
    assert meta["metrics"]["mean_stiffness_nm_per_rad"] == pytest.approx(mean_k)

    pdf = files["PDF report"].read_bytes()
    assert pdf.startswith(b"%PDF-") and b"%%EOF" in pdf[-1024:] and len(pdf) > 10_000
    report = "\n".join(page.extract_text() for page in PdfReader(files["PDF report"]).pages)
    named = ("Variable impedance (schedule)", f"Schedule: {SCHEDULE_NAME}", "Emergency stop", "steps/min")
    for words in named:
        assert words in report, words
    _assert_plain_report(report)  # the screens' list, the report too
    assert "Walker" not in report  # pseudonymised: no name

    with zipfile.ZipFile(files["All (ZIP)"]) as archive:
        names = archive.namelist()
        for ext in (".csv", ".parquet", ".c3d", ".json", ".pdf"):
            assert any(n.endswith(ext) for n in names), names
        inner = next(n for n in names if n.endswith(".csv"))
        assert archive.read(inner) == files["CSV"].read_bytes()


def _assert_plain_report(report: str) -> None:
    """No developer strings in a report's text, beside the code each named fault keeps in brackets
    for the engineer (backend/export/report_words.py event_text), as a screen's detail line does."""
    found = developer_words(re.sub(r"\(code\s+\w+\)", "", report))
    assert not found, f"developer language in the PDF report: {found}"


def _check_named_exports(console: Any, directory: Path, shown: dict[str, str]) -> None:
    """The same six downloads with the patient's name, for the clinic's own record: the samples are
    the pseudonymised ones, the name and birth date are in the metadata and on the report."""
    console.page.get_by_label("Pseudonymised (no name, no birth date)").uncheck()
    directory.mkdir()
    files = download_all(console, directory)
    assert len(list(csv.DictReader(io.StringIO(files["CSV"].read_text())))) == int(shown["Samples"])
    assert pq.read_table(files["Parquet"]).num_rows == int(shown["Samples"])
    assert ezc3d.c3d(str(files["C3D"]))["data"]["analogs"].shape[-1] == int(shown["Samples"])
    meta = json.loads(files["JSON"].read_text())
    assert meta["pseudonymised"] is False
    named = meta["patient"]
    assert (named["last_name"], named["first_name"], named["birth_date"]) == ("Walker", "Wanda", "1968-09-21")
    report = "\n".join(page.extract_text() for page in PdfReader(files["PDF report"]).pages)
    assert "Walker" in report
    _assert_plain_report(report)
    with zipfile.ZipFile(files["All (ZIP)"]) as archive:
        assert len(archive.namelist()) >= 5, archive.namelist()


# The walk is about 20 s of it; the whole test has taken 4 min at load average 9 (other work on the machine).
@pytest.mark.timeout(480)
def test_a_whole_therapy_session(stack_console: Any, tmp_path: Path) -> None:
    console = stack_console
    known = len(controller_faults(console.backend))
    # What the screen must come to show, it may take a loaded machine longer than the default 5 s.
    expect.set_options(timeout=15_000)
    try:
        _therapy(console, tmp_path)
    except (AssertionError, PlaywrightError) as exc:
        # Every failure fails, on a loaded machine too; it names the load and the controller's faults.
        load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
        exc.add_note(f"load average {load}; controller faults: {controller_faults(console.backend)[known:]}")
        raise
    finally:
        expect.set_options(timeout=5_000)
        # Leave the simulated patient as found for the next test on this stack.
        set_behaviour(console, "held")


def _therapy(console: Any, tmp_path: Path) -> None:
    console.sign_in("clinician")
    patient_id = _create_patient(console, "WALK-030")
    _write_schedule(console)
    _connect_and_calibrate(console)
    # The walker keeps its own 3.0 s cycle: the orthosis follows its pace, estimated from the knee.
    session_id = _prepare_and_start(console, patient_id, patient_leads=True)
    watched = _walk(console, session_id)
    _check_walking(watched)
    unconfirmed = _emergency_stop_and_reset(console, earlier_fault=bool(watched.cut_short))
    _continue_and_finish(console)
    shown = _review(console, session_id, watched)
    _check_exports(download_all(console, tmp_path), shown, watched.walked_s, switched=not watched.cut_short)
    _check_named_exports(console, tmp_path / "named", shown)
    if watched.cut_short:
        # Everything after the walk was checked (what a clinician sees after a trip); the trip fails.
        pytest.fail(f"the {WALK_S:.0f} s walk was cut short {watched.cut_short}; {unconfirmed}")
