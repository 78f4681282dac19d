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
    base_url = console.backend.base_url
    # Every address the page and its frames reach, WebSockets included: the console's origin only.
    reached: list[str] = []
    page.on("request", lambda r: reached.append(r.url))
    page.on("websocket", lambda ws: reached.append(ws.url))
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
    # ... served through the backend's login on the console's origin (backend/viser_proxy.py), and
    # its scene came over the proxied WebSocket: the read-out is viser's, sent by the backend's scene.
    frame.content_frame.locator(".genu-knee-readout").first.wait_for(state="attached", timeout=20_000)
    assert frame.element_handle().content_frame().url.startswith(f"{base_url}/viser/live/")
    ws_origin = "ws://" + base_url.removeprefix("http://")
    assert f"{ws_origin}/viser/live" in [u.split("?")[0].rstrip("/") for u in reached]
    foreign = [u for u in reached if not u.startswith((base_url, ws_origin, f"blob:{base_url}/", "data:"))]
    assert foreign == []
    response = page.request.get("/")
    assert "frame-ancestors 'self'" in response.headers["content-security-policy"]
    page.goto("/#/patients")
    expect(page.get_by_role("heading", name="Patients", exact=True)).to_be_visible()
    assert page.evaluate("window.__cspViolations || []") == []


def test_an_attackers_script_without_a_login_reaches_no_3d_view(console: Any) -> None:
    """A page of another site in the same browser, and a script with no cookie, get 401 / 403 on
    the 3D view's page and on its WebSocket, while a signed-in console still shows the view."""
    page = console.page
    base_url = console.backend.base_url
    ws_url = "ws://" + base_url.removeprefix("http://") + "/viser/live"
    page.goto(f"{base_url}/api/health")  # this origin, no login
    status = page.evaluate("async (u) => (await fetch(u)).status", f"{base_url}/viser/live/")
    assert status == 401
    opened = page.evaluate(
        """(u) => new Promise((done) => {
             const ws = new WebSocket(u, ['viser-v' + '0']);
             ws.onopen = () => { ws.close(); done('open'); };
             ws.onerror = () => done('refused');
           })""",
        ws_url,
    )
    assert opened == "refused"
    with httpx.Client(base_url=base_url, timeout=10) as client:
        assert client.get("/viser/live/").status_code == 401
        assert client.get("/viser/replay/").status_code == 401
        upgrade = client.get(
            "/viser/live/",
            headers={"Connection": "Upgrade", "Upgrade": "websocket", "Sec-WebSocket-Version": "13",
                     "Sec-WebSocket-Key": "dGhlIHNhbXBsZSBub25jZQ==", "Origin": base_url},
        )  # fmt: skip
        assert upgrade.status_code == 403
    # Signed in, then a page of another site opens the socket with the browser's cookie: refused.
    console.sign_in("clinician")
    page.goto(f"{base_url}/#/patients")
    expect(page.get_by_role("heading", name="Patients", exact=True)).to_be_visible()
    assert page.evaluate("async (u) => (await fetch(u)).status", f"{base_url}/viser/live/") == 200
    attacker_page = {"body": "<title>x</title>", "content_type": "text/html"}
    page.route("http://attacker.test/**", lambda route: route.fulfill(**attacker_page))
    page.goto("http://attacker.test/")  # a page of another site, no policy of Genu's on it
    opened = page.evaluate(
        """(u) => new Promise((done) => {
             const ws = new WebSocket(u);
             ws.onopen = () => { ws.close(); done('open'); };
             ws.onerror = () => done('refused');
           })""",
        ws_url,
    )
    assert opened == "refused"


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
