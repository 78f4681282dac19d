"""The console under its Content-Security-Policy in a real browser, and a one-time password replaced
at first sign-in."""

from __future__ import annotations

import re
from typing import Any

import httpx
import pytest
from playwright.sync_api import expect

from tests.e2e.conftest import login

pytestmark = pytest.mark.e2e

#: Collects every CSP violation of the page (and of each frame) as the browser reports it.
CSP_WATCH = """
document.addEventListener('securitypolicyviolation', (e) => {
  (window.__cspViolations = window.__cspViolations || []).push(e.violatedDirective + ' ' + e.blockedURI);
});
"""


def test_the_console_and_the_embedded_3d_view_pass_the_csp(console: Any, seed_patient: Any) -> None:
    page = console.page
    page.add_init_script(CSP_WATCH)
    patient_id = seed_patient("CSP-1")
    console.sign_in("clinician")
    page.goto(f"/#/patients/{patient_id}")
    page.get_by_role("link", name="Start a session").click()
    page.get_by_label("Mode").select_option("transparent")
    page.get_by_role("button", name="Prepare session").click()
    expect(page.get_by_role("heading", name=re.compile("Live session"))).to_be_visible()
    frame = page.locator("iframe.viser")
    expect(frame).to_be_visible()
    frame.content_frame.locator("canvas").first.wait_for(timeout=20_000)  # viser's page ran in the frame
    response = page.request.get("/")
    assert "frame-ancestors 'self'" in response.headers["content-security-policy"]
    page.goto("/#/patients")
    expect(page.get_by_role("heading", name="Patients", exact=True)).to_be_visible()
    assert page.evaluate("window.__cspViolations || []") == []


def test_a_one_time_password_is_replaced_at_first_sign_in(console: Any) -> None:
    base_url = console.backend.base_url
    with httpx.Client(base_url=base_url, headers={"Origin": base_url}, timeout=10) as client:
        csrf = login(client, "admin")
        created = client.post(
            "/api/accounts",
            headers={"X-Genu-CSRF": csrf},
            json={"username": "new.clinician", "display_name": "Nora New", "role": "clinician",
                  "password": "amber-thistle-quiver-8"},
        )  # fmt: skip
        assert created.status_code == 201, created.text
    page = console.page
    page.goto("/")
    page.get_by_label("User name").fill("new.clinician")
    page.get_by_label("Password").fill("amber-thistle-quiver-8")
    page.get_by_role("button", name="Sign in").click()
    expect(page.get_by_role("heading", name="Choose your own password")).to_be_visible()
    page.get_by_label("Current password").fill("amber-thistle-quiver-8")
    page.get_by_label("New password", exact=True).fill("aaaaaaaaaa")
    page.get_by_label("New password again").fill("aaaaaaaaaa")
    page.get_by_role("button", name="Save and continue").click()
    expect(page.locator(".notice-error, .notice")).to_contain_text(re.compile("guess", re.IGNORECASE))
    page.get_by_label("New password", exact=True).fill("cobalt-lighthouse-fern-31")
    page.get_by_label("New password again").fill("cobalt-lighthouse-fern-31")
    page.get_by_role("button", name="Save and continue").click()
    expect(page.get_by_role("heading", name="Patients", exact=True)).to_be_visible()
