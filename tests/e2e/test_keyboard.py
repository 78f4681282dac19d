"""The console by keyboard alone: on every screen Tab reaches every control (and the STOP button,
which Enter presses), dialogs open with Enter, close with Escape (which is also the stop) and
confirm with Space on their button. Screens and who sees them: tests/e2e/test_console.py."""

from __future__ import annotations

import re
from typing import Any

import pytest
from playwright.sync_api import expect

from tests.e2e.keyboard import tab_through
from tests.e2e.test_console import SCREENS

pytestmark = pytest.mark.e2e


@pytest.mark.parametrize(("who", "path_pattern", "heading"), SCREENS, ids=[s[1] for s in SCREENS])
def test_every_control_and_the_stop_are_reached_by_tab(
    console: Any, who: str, path_pattern: str, heading: str
) -> None:
    page = console.page
    console.sign_in(who)
    page.goto(f"/#{path_pattern.format(demo=console.backend.demo_patient_id)}")
    expect(page.get_by_role("heading", name=re.compile(re.escape(heading)))).to_be_visible()
    page.wait_for_load_state("networkidle")
    reached = tab_through(page, path_pattern)
    # STOP is a Tab stop near the top of every screen and Enter presses it.
    stop = page.get_by_test_id("estop")
    stop_at = reached.index(stop.get_attribute("data-kbd") or "")
    assert stop_at < 12, (stop_at, reached)
    stop.focus()
    with page.expect_request(lambda r: r.url.endswith("/api/device/estop") and r.method == "POST"):
        page.keyboard.press("Enter")


def test_a_dialog_by_keyboard_alone(console: Any) -> None:
    page = console.page
    console.sign_in("clinician")
    page.goto(f"/#/patients/{console.backend.demo_patient_id}/schedules/new")
    end = page.get_by_label("End, phase 1")
    end.focus()
    page.keyboard.press("Control+A")
    page.keyboard.type("40")
    expect(page.get_by_label("Start, phase 2")).to_have_value("40")
    reset = page.get_by_role("button", name="Reset to one phase")
    reset.focus()
    page.keyboard.press("Enter")
    dialog = page.get_by_role("dialog", name="Discard the unsaved changes?")
    expect(dialog).to_be_visible()
    # The dialog takes the focus, on its safe choice.
    expect(dialog.get_by_role("button", name="Cancel")).to_be_focused()
    # Escape is the emergency stop everywhere; it also cancels the dialog, never confirms it.
    with page.expect_request(lambda r: r.url.endswith("/api/device/estop")):
        page.keyboard.press("Escape")
    expect(dialog).to_be_hidden()
    expect(page.get_by_label("Start, phase 2")).to_have_value("40")
    reset.focus()
    page.keyboard.press("Space")
    expect(dialog).to_be_visible()
    page.keyboard.press("Tab")
    expect(dialog.get_by_role("button", name="Discard changes")).to_be_focused()
    page.keyboard.press("Space")
    expect(dialog).to_be_hidden()
    expect(page.get_by_label("Start, phase 2")).to_have_count(0)  # one phase left
    expect(page.get_by_label("End, phase 1")).to_have_value("100")
