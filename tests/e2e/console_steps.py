"""Steps and read-outs the console's browser tests on the whole system share: numbers off the
screen, a session's start, the simulated patient and drive faults through the backend API, the
session's recorded events, the review's 3D replay to its end, the downloads."""

from __future__ import annotations

import re
import time
import warnings
from pathlib import Path
from typing import Any

import httpx
from playwright.sync_api import expect

from tests.e2e.plain_words import check_view_chrome


def number(text: str, unit: str) -> float:
    m = re.fullmatch(rf"(-?\d+(?:\.\d+)?) ?{re.escape(unit)}", text.strip())
    assert m, f"{text!r} is not a number in {unit}"
    return float(m.group(1))


def stat(page: Any, label: str) -> str:
    return (page.locator(".stat", has_text=label).locator(".stat-value").text_content() or "").strip()


def fact(page: Any, scope: Any, term: str) -> str:
    """The <dd> after the <dt> named `term` in a facts list."""
    return (scope.locator(f"dt:text-is('{term}') + dd").text_content() or "").strip()


def start_and_wait_running(page: Any) -> None:
    """Start on the live screen, and wait until the session runs or the screen says why not (a
    failed start fails with the screen's words)."""
    page.get_by_role("button", name="Start", exact=True).click()
    page.wait_for_function(
        "() => document.querySelector('[data-testid=session-state]').dataset.state === 'running'"
        " || document.querySelector('.live .notice-error') !== null",
        timeout=20_000,
    )
    said = page.locator(".live .notice-error").all_inner_texts()
    state = page.get_by_test_id("session-state").get_attribute("data-state")
    assert state == "running", f"the session did not start: {said}"


def reset_earlier_fault(page: Any) -> None:
    """A fault already on the device before this session starts is reset as a clinician would,
    and named in the warnings summary so it is never silent."""
    card = page.get_by_test_id("fault-card")
    if card.count() == 0:
        return
    warnings.warn(f"a fault was on the device before the session: {card.inner_text()!r}", stacklevel=2)
    card.get_by_role("button", name="Reset fault…").click()
    page.get_by_role("dialog", name="Reset the fault?").get_by_role("button", name="Reset fault").click()
    expect(card).to_have_count(0)


def set_behaviour(console: Any, behaviour: str) -> None:
    """The simulated patient's behaviour through the backend API (POST /api/sim/behaviour)."""
    base = console.backend.base_url
    with httpx.Client(base_url=base, headers={"Origin": base}, timeout=15) as c:
        r = c.post("/api/auth/login", json={"username": "clinician", "password": console.password})
        r.raise_for_status()
        headers = {"X-Genu-CSRF": str(r.json()["csrf_token"])}
        c.post("/api/sim/behaviour", headers=headers, json={"behaviour": behaviour}).raise_for_status()


#: The torque a patient feels (frontend/src/live/torqueFeel.ts FELT_TORQUE_NM).
FELT_TORQUE_NM = 3.0


def torque_feel_said(page: Any, scope: Any, words: str) -> None:
    """Within 6 s the screen either says what the patient feels, with the torque in N·m, or reads a
    torque under what a patient feels; a felt torque without a word fails."""
    note = scope.get_by_test_id("torque-feel")
    deadline = time.monotonic() + 6.0
    felt: list[float] = []
    while time.monotonic() < deadline:
        if note.count() and note.is_visible():
            expect(note).to_contain_text(words)
            expect(note).to_contain_text(re.compile(r"up to \d+\.\d N·m"))
            return
        felt.append(abs(number(stat(page, "Measured torque"), "N·m")))
        page.wait_for_timeout(250)
    assert max(felt) < FELT_TORQUE_NM + 0.5, f"{felt} N·m felt, and nothing said it ({words!r})"


def session_events(console: Any, session_id: int) -> list[str]:
    """The kinds of a session's recorded events, oldest first (GET /api/sessions/{id}/events)."""
    base = console.backend.base_url
    with httpx.Client(base_url=base, headers={"Origin": base}, timeout=15) as c:
        login = {"username": "clinician", "password": console.password}
        c.post("/api/auth/login", json=login).raise_for_status()
        r = c.get(f"/api/sessions/{session_id}/events")
        r.raise_for_status()
        return [str(e["kind"]) for e in r.json()]


#: Records once each hint shown beside a disabled Resume or Reset (window.__heldBack).
HELD_BACK_WATCH = """() => { window.__heldBack = [];
  new MutationObserver(() => {
    const e = document.querySelector('[data-testid=coming-to-rest]');
    const t = e ? e.textContent.trim() : null;
    if (t && !window.__heldBack.includes(t)) window.__heldBack.push(t);
  }).observe(document.body, { subtree: true, childList: true, characterData: true }); }"""


def sim_fault(console: Any, fault: str, active: bool) -> None:
    """A fault of the simulated drive through the backend API (POST /api/sim/faults)."""
    base = console.backend.base_url
    with httpx.Client(base_url=base, headers={"Origin": base}, timeout=15) as c:
        r = c.post("/api/auth/login", json={"username": "clinician", "password": console.password})
        r.raise_for_status()
        headers = {"X-Genu-CSRF": str(r.json()["csrf_token"])}
        body = {"fault": fault, "active": active}
        c.post("/api/sim/faults", headers=headers, json=body).raise_for_status()


def replay_to_the_end(page: Any) -> None:
    """The 3D replay, its slider moved to its very end: the pose there, and no error."""
    page.get_by_role("button", name="Replay in 3D").click()
    view = page.get_by_test_id("replay-view")
    expect(view).to_be_visible(timeout=30_000)
    check_view_chrome(view.element_handle().content_frame())
    slider = page.get_by_label("Replay time")
    end = slider.evaluate(
        """(el) => {
             const set = Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, 'value').set;
             set.call(el, el.max);
             el.dispatchEvent(new Event('input', { bubbles: true }));
             return Number(el.value);
           }"""
    )
    pose = page.get_by_test_id("replay-pose")
    expect(pose).to_have_attribute("data-session-t-s", re.compile(r"^\d"))
    page.wait_for_function(
        "(end) => Number(document.querySelector('[data-testid=replay-pose]').dataset.sessionTS) > end - 1",
        arg=end,
        timeout=15_000,
    )
    expect(page.locator(".notice-error")).to_have_count(0)
    expect(page.get_by_test_id("replay-view")).to_be_visible()


def download_all(console: Any, directory: Path) -> dict[str, Path]:
    page = console.page
    files: dict[str, Path] = {}
    for label in ("CSV", "Parquet", "C3D", "JSON", "PDF report", "All (ZIP)"):
        with page.expect_download() as dl:
            page.get_by_role("link", name=label, exact=True).click()
        path = directory / dl.value.suggested_filename
        dl.value.save_as(path)
        files[label] = path
    return files


def controller_faults(stack: Any) -> list[str]:
    """The controller's log lines naming a fault, oldest first (named with a failure)."""
    log = stack.db_path.parent / "controller.log"
    return [line for line in log.read_text().splitlines() if "fault" in line.lower()]
