"""The console in a real browser against a real backend: sign-in, patients, the emergency stop on
every screen, field errors, the schedule editor. Screenshots in test-artifacts/e2e/."""

from __future__ import annotations

import importlib.util
import re
from typing import Any

import pytest
from playwright.sync_api import expect

from tests.e2e.plain_words import assert_plain, check_layout

pytestmark = pytest.mark.e2e


#: Every screen of the console (who sees it, path, heading it shows).
SCREENS = (
    ("clinician", "/patients", "Patients"),
    ("clinician", "/patients/new", "New patient"),
    ("clinician", "/patients/{demo}", "Demo, Dana"),
    ("clinician", "/patients/{demo}/schedules/new", "New stiffness schedule"),
    ("clinician", "/live", "New session"),
    ("clinician", "/device", "Device"),
    ("clinician", "/engineering", "Tests and controller design"),
    ("trainee", "/trainee", "Trainee practice"),
    ("admin", "/admin", "Accounts"),
)


def test_sign_in_shows_the_patients_page(console: Any) -> None:
    page = console.page
    page.goto("/")
    expect(page.get_by_role("heading", name="Sign in to the therapy console")).to_be_visible()
    console.shot("01-sign-in")
    page.get_by_label("User name").fill("clinician")
    page.get_by_label("Password").fill("wrong password")
    page.get_by_role("button", name="Sign in").click()
    expect(page.get_by_role("alert")).to_contain_text("Wrong user name or password")
    console.sign_in("clinician")
    expect(page.get_by_test_id("patients-table")).to_contain_text("Demo, Dana")
    expect(page.get_by_test_id("patients-table")).to_contain_text("15.0 N·m")
    console.shot("02-patients")


def test_emergency_stop_is_on_every_screen_and_bound_to_escape(console: Any) -> None:
    page = console.page
    for username in ("admin", "trainee", "clinician"):
        console.sign_in(username)
        for who, path_pattern, heading in SCREENS:
            if who != username:
                continue
            path = path_pattern.format(demo=console.backend.demo_patient_id)
            page.goto(f"/#{path}")
            expect(page.get_by_role("heading", name=re.compile(re.escape(heading)))).to_be_visible()
            stop = page.get_by_test_id("estop")
            expect(stop).to_be_visible()
            expect(stop).to_be_in_viewport()
            console.shot(f"03-{who}{path_pattern.replace('/', '-').replace('{demo}', 'id')}")
        page.get_by_role("button", name="Sign out").click()
        page.get_by_role("button", name="Sign in").wait_for()
    console.sign_in("clinician")
    # Escape stops from anywhere, even while typing in a field.
    page.goto("/#/patients/new")
    page.get_by_label("First name").click()
    with page.expect_request(lambda r: r.url.endswith("/api/device/estop") and r.method == "POST") as req:
        page.keyboard.press("Escape")
    assert req.value.post_data_json["reason"]
    # No controller runs here: the console must say the stop was NOT confirmed, never pretend.
    expect(page.locator(".estop-state")).to_contain_text("NOT confirmed")


def test_patient_field_errors_are_shown_at_the_field(console: Any) -> None:
    page = console.page
    console.sign_in("clinician")
    page.goto("/#/patients/new")
    # The defaults and the maximum are the orthosis's configured limits (GET /api/limits; no
    # controller answers here, so the configuration's defaults: 10 N·m).
    torque = page.get_by_label("Torque limit")
    expect(torque).to_have_value("10")
    expect(torque).to_have_attribute("max", "10")
    page.get_by_label("First name").fill("Erik")
    page.get_by_label("Last name").fill("Example")
    page.get_by_label("Birth date").fill("1975-01-01")
    page.get_by_role("button", name="Save patient").click()
    # The record number was left empty: the server's 422 is shown beside that field.
    field = page.locator(".field.has-error", has=page.get_by_label("Record number"))
    expect(field).to_be_visible()
    expect(field.locator(".field-error")).to_have_text("Please fill this in.")
    expect(page.get_by_text("Traceback")).to_have_count(0)
    assert_plain(page, "new patient")
    console.shot("04-patient-field-error")
    page.get_by_label("Record number").fill("E2E-042")
    page.get_by_role("button", name="Save patient").click()
    expect(page.get_by_role("heading", name=re.compile("Example, Erik"))).to_be_visible()
    console.shot("05-patient-page")


def test_schedule_is_edited_by_dragging_and_saved_as_a_version(console: Any) -> None:
    page = console.page
    console.sign_in("clinician")
    page.goto(f"/#/patients/{console.backend.demo_patient_id}/schedules/new")
    chart = page.get_by_test_id("schedule-chart")
    expect(chart).to_be_visible()
    stiffness = page.get_by_label("Stiffness, phase 2")
    before = float(stiffness.input_value())
    handle = page.get_by_test_id("k-handle-1")
    box = handle.bounding_box()
    assert box is not None
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x, y - 60, steps=6)
    page.mouse.up()
    after = float(stiffness.input_value())
    assert after > before, (before, after)
    # Keyboard works too: ArrowDown on the focused handle lowers it by 1 N·m/rad.
    handle.focus()
    page.keyboard.press("ArrowDown")
    assert float(stiffness.input_value()) == pytest.approx(after - 1)
    console.shot("06-schedule-editor")
    page.get_by_role("button", name="Create schedule").click()
    expect(page.get_by_label("Version")).to_be_visible()
    expect(page.get_by_role("heading", name=re.compile("Schedule:"))).to_be_visible()


def test_schedule_phases_stay_contiguous_and_unsaved_edits_are_never_dropped(console: Any) -> None:
    page = console.page
    console.sign_in("clinician")
    patient = console.backend.demo_patient_id
    page.goto(f"/#/patients/{patient}/schedules/new")
    # A phase's end typed in the table moves the next phase's start with it.
    page.get_by_label("End, phase 1").fill("45")
    expect(page.get_by_label("Start, phase 2")).to_have_value("45")
    expect(page.locator("[data-testid=phase-table] .field-error")).to_have_count(0)
    expect(page.get_by_role("button", name="Create schedule")).to_be_enabled()
    expect(page.get_by_test_id("schedule-unsaved")).to_be_visible()
    # Leaving asks first; Cancel keeps the edits on screen.
    page.get_by_role("link", name="Back to patient").click()
    dialog = page.get_by_role("dialog", name="Discard the unsaved changes?")
    expect(dialog).to_be_visible()
    assert_plain(page, "schedule discard")
    console.shot("08-schedule-unsaved")
    dialog.get_by_role("button", name="Cancel").click()
    expect(dialog).to_be_hidden()
    expect(page.get_by_label("End, phase 1")).to_have_value("45")
    # A template would replace the phases: it asks too.
    page.get_by_label("Start from a template").select_option(index=1)
    expect(dialog).to_be_visible()
    dialog.get_by_role("button", name="Cancel").click()
    expect(page.get_by_label("End, phase 1")).to_have_value("45")
    # The header's links ask as well; Discard leaves.
    page.get_by_role("link", name="Patients", exact=True).click()
    expect(dialog).to_be_visible()
    dialog.get_by_role("button", name="Discard changes").click()
    expect(page.get_by_role("heading", name="Patients", exact=True)).to_be_visible()
    # Nothing edited: no question.
    page.goto(f"/#/patients/{patient}/schedules/new")
    page.get_by_role("link", name="Back to patient").click()
    expect(page.get_by_role("heading", name=re.compile("Demo, Dana"))).to_be_visible()


def test_console_is_keyboard_navigable(console: Any) -> None:
    page = console.page
    console.sign_in("clinician")
    page.goto("/#/patients")
    page.keyboard.press("Tab")
    assert page.evaluate("document.activeElement.textContent") == "Skip to content"
    reached = []
    for _ in range(15):  # shell: brand, nav, device badge, sign out, then STOP
        page.keyboard.press("Tab")
        reached.append(
            page.evaluate("document.activeElement.dataset.testid || document.activeElement.textContent")
        )
        if reached[-1] == "estop":
            break
    assert reached[-1] == "estop", reached
    assert "Patients" in reached and "Device" in reached
    # Enter on a focused link navigates, like a click.
    page.get_by_role("link", name="Device", exact=True).focus()
    page.keyboard.press("Enter")
    expect(page.get_by_role("heading", name="Device", exact=True)).to_be_visible()


def test_tablet_layout_keeps_the_stop_in_view(console: Any) -> None:
    page = console.page
    page.set_viewport_size({"width": 820, "height": 1180})
    console.sign_in("clinician")
    expect(page.get_by_test_id("estop")).to_be_in_viewport()
    console.shot("07-tablet-patients")


def test_session_is_prepared_and_reviewed_with_friendly_errors(console: Any, seed_patient: Any) -> None:
    page = console.page
    patient_id = seed_patient("NO-SCHEDULE-1")
    console.sign_in("clinician")
    page.goto(f"/#/patients/{patient_id}")
    page.get_by_role("link", name="Start a session").click()
    expect(page.get_by_role("heading", name="New session")).to_be_visible()
    # An impedance mode needs a schedule; this patient has none: the server says so at the field.
    page.get_by_label("Mode").select_option("fixed_impedance")
    page.get_by_role("button", name="Prepare session").click()
    field = page.locator(".field.has-error", has=page.get_by_label("Stiffness schedule"))
    expect(field.locator(".field-error")).to_contain_text(re.compile("schedule", re.IGNORECASE))
    console.shot("08-session-needs-schedule")
    # The form holds together at the clinic's screen sizes (names of patients and schedules whole).
    check_layout(page, "new-session")
    page.get_by_label("Mode").select_option("transparent")
    page.get_by_role("button", name="Prepare session").click()
    expect(page.get_by_role("heading", name=re.compile("Live session"))).to_be_visible()
    expect(page.get_by_test_id("session-state")).to_have_attribute("data-state", "created")
    expect(page.get_by_test_id("session-state")).to_have_text("Prepared")
    for chart in ("chart-angle", "chart-torque", "chart-phase"):
        expect(page.get_by_test_id(chart)).to_be_visible()
    expect(page.locator("iframe.viser")).to_be_visible()  # the real viser server behind GET /api/viser
    console.shot("08-live-session-no-controller")
    # No controller runs: starting must fail with a sentence, not a dump, and change nothing.
    page.get_by_role("button", name="Start", exact=True).click()
    alert = page.locator(".notice-error")
    expect(alert).to_be_visible()
    expect(alert).not_to_contain_text("Traceback")
    expect(alert).not_to_contain_text("{")
    expect(page.get_by_test_id("session-state")).to_have_attribute("data-state", "created")
    # STOP works over an open dialog: Finish asks first, and the header's STOP is not behind it.
    page.get_by_role("button", name="Finish").click()
    dialog = page.get_by_role("dialog", name="Finish the session?")
    expect(dialog).to_be_visible()
    with page.expect_request(lambda r: r.url.endswith("/api/device/estop") and r.method == "POST"):
        page.get_by_test_id("estop").click(timeout=3_000)
    expect(dialog).to_be_visible()  # nothing else happened behind it
    dialog.get_by_role("button", name="Cancel").click()
    expect(dialog).to_be_hidden()
    expect(page.get_by_test_id("session-state")).to_have_attribute("data-state", "created")
    page.get_by_label("Session note").fill("Patient arrived tired")
    page.get_by_role("button", name="Add note").click()
    expect(page.get_by_label("Session note")).to_have_value("")
    page.get_by_role("link", name="Review").click()
    expect(page.get_by_role("heading", name=re.compile("Session review"))).to_be_visible()
    expect(page.locator(".events")).to_contain_text("Patient arrived tired")
    for label in ("CSV", "Parquet", "C3D", "JSON", "PDF report", "All (ZIP)"):
        link = page.get_by_role("link", name=label, exact=True)
        expect(link).to_have_attribute("href", re.compile(r"/export/\w+\?pseudonymised=true$"))
    console.shot("09-session-review")


def _modules_missing(*names: str) -> list[str]:
    missing = []
    for name in names:
        try:
            found = importlib.util.find_spec(name) is not None
        except ModuleNotFoundError:
            found = False
        if not found:
            missing.append(name)
    return missing


_STACK_MISSING = _modules_missing("controller.app", "controller.device.sim_process", "backend.device_link")


@pytest.mark.slow
@pytest.mark.skipif(
    bool(_STACK_MISSING),
    reason=f"needs the controller process and the simulated EPOS node: missing {', '.join(_STACK_MISSING)}",
)
def test_device_panel_against_the_controller(stack_console: Any) -> None:
    console, page = stack_console, stack_console.page
    console.sign_in("clinician")
    page.goto("/#/device")
    page.get_by_role("button", name="Connect simulated").click()
    expect(page.get_by_test_id("drive-state")).not_to_have_text("—", timeout=20_000)
    expect(page.get_by_text(re.compile(r"Running at \d+ Hz"))).to_be_visible()
    # The drive's state in a word; its CiA 402 name only in the engineer's detail line.
    in_a_word = re.compile(r"^(Starting|Off|Ready|Enabled|Quick stop|Fault)")
    expect(page.get_by_test_id("drive-state")).to_contain_text(in_a_word)
    assert_plain(page, "device")
    fault_card = page.get_by_test_id("fault-card")
    if fault_card.count() == 0:
        return  # no fault to reset on this run
    # A fault shows its reason, and the reset asks first; cancelling sends nothing.
    expect(fault_card.locator("p").first).not_to_be_empty()
    fault_card.get_by_role("button", name="Reset fault…").click()
    dialog = page.get_by_role("dialog", name="Reset the fault?")
    expect(dialog).to_be_visible()
    dialog.get_by_role("button", name="Cancel").click()
    expect(dialog).to_be_hidden()
    fault_card.get_by_role("button", name="Reset fault…").click()
    with page.expect_response(lambda r: r.url.endswith("/api/device/reset-fault")) as reset:
        dialog.get_by_role("button", name="Reset fault").click()
    assert reset.value.status == 200, reset.value.text()
    console.shot("10-stack-device-reset")


@pytest.mark.slow
@pytest.mark.skipif(
    bool(_STACK_MISSING),
    reason=f"needs the controller process and the simulated EPOS node: missing {', '.join(_STACK_MISSING)}",
)
def test_trainee_picks_a_behaviour_and_injects_a_fault(stack_console: Any) -> None:
    console, page = stack_console, stack_console.page
    console.sign_in("trainee")
    page.goto("/#/device")
    expect(page.get_by_role("button", name="Connect orthosis")).to_have_count(0)  # simulated only
    # No Connect: what a trainee expects of a practice orthosis that is already there.
    page.goto("/#/trainee")
    expect(page.get_by_test_id("device-badge")).to_contain_text("Simulated", timeout=15_000)
    expect(page.get_by_test_id("trainee-waiting")).to_have_count(0)
    page.get_by_role("radio", name=re.compile("walker")).check()
    page.get_by_role("button", name="Apply behaviour").click()
    expect(page.locator(".notice-ok")).to_contain_text("walker")
    fault = page.get_by_role("button", name="Motor over-current")
    fault.click()
    expect(page.get_by_role("button", name="Clear: Motor over-current")).to_have_attribute(
        "aria-pressed", "true"
    )
    console.shot("13-stack-trainee-fault")
    page.get_by_role("button", name="Clear: Motor over-current").click()
    expect(page.get_by_role("button", name="Motor over-current", exact=True)).to_have_attribute(
        "aria-pressed", "false"
    )
    # Leave the simulated patient as found: a walker keeps loading the unpowered orthosis, and the
    # supervisor rightly keeps tripping on the torque it measures.
    page.get_by_role("radio", name=re.compile("held")).check()
    page.get_by_role("button", name="Apply behaviour").click()
    expect(page.locator(".notice-ok")).to_contain_text("held")
    # ... and the drive without the fault the practice left: reset, as the practice teaches.
    page.goto("/#/device")
    expect(page.get_by_test_id("drive-state")).not_to_have_text("—")
    card = page.get_by_test_id("fault-card")
    if card.count() > 0:
        card.get_by_role("button", name="Reset fault…").click()
        page.get_by_role("dialog", name="Reset the fault?").get_by_role("button", name="Reset fault").click()
        expect(card).to_have_count(0)
