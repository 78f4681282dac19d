"""The engineer's Tests screen on the whole system (simulated EPOS, controller, backend): the design
check of the torque loop, a bad test parameter refused at its field, and a short torque-bandwidth
test run with its fixture step, progress and result, whose figures match the controller's."""

from __future__ import annotations

import re
from typing import Any

import httpx
import pytest
from playwright.sync_api import expect

from tests.e2e.conftest import DEMO_PASSWORD
from tests.e2e.plain_words import assert_plain

pytestmark = [pytest.mark.e2e, pytest.mark.slow]


def _api_result(console: Any) -> dict[str, Any]:
    base = console.backend.base_url
    with httpx.Client(base_url=base, headers={"Origin": base}, timeout=15) as c:
        login = {"username": "clinician", "password": DEMO_PASSWORD}
        c.post("/api/auth/login", json=login).raise_for_status()
        r = c.get("/api/characterization/results/torque_bandwidth")
        r.raise_for_status()
        return dict(r.json())


def test_a_short_torque_bandwidth_test_from_the_tests_screen(stack_console: Any) -> None:
    console = stack_console
    page = console.page
    console.sign_in("clinician")
    page.get_by_role("link", name="Device", exact=True).click()
    page.get_by_role("button", name="Connect simulated").click()
    expect(page.get_by_test_id("drive-state")).not_to_have_text("—", timeout=20_000)

    page.get_by_role("link", name="Tests", exact=True).click()
    expect(page.get_by_role("heading", name="Tests and controller design")).to_be_visible()
    expect(page.get_by_test_id("design-verdict")).to_have_text("Passed: enabling allowed", timeout=20_000)
    check = page.get_by_test_id("design-check")
    expect(check).to_contain_text(re.compile(r"\d+\.\d dB"))  # the gain margin, with its unit

    page.get_by_label("Test", exact=True).select_option("torque_bandwidth")
    # Beyond the torque limit: the server's refusal is shown at the field, nothing starts.
    page.get_by_label("Torque amplitude").fill("40")
    page.get_by_role("button", name="Start torque bandwidth").click()
    field_error = page.locator(".field.has-error", has=page.get_by_label("Torque amplitude"))
    expect(field_error.locator(".field-error")).to_contain_text("15")
    expect(page.get_by_test_id("test-progress")).to_have_count(0)

    # A short protocol (that of tests/integration/test_characterization_on_controller.py): two 6 s
    # sweeps to 20 Hz at 3 N m.
    page.get_by_label("Torque amplitude").fill("3")
    page.get_by_label("Highest frequency").fill("20")
    page.get_by_label("Sweep duration").fill("6")
    page.get_by_label("Repetitions").fill("2")
    page.get_by_role("button", name="Start torque bandwidth").click()
    fixture = page.get_by_test_id("test-fixture")
    expect(fixture).to_contain_text("Clamp the knee", timeout=20_000)
    fixture.get_by_role("button", name=re.compile("The knee is clamped")).click()
    expect(page.get_by_test_id("test-progress")).to_be_visible()
    console.shot("40-engineering-test-running")

    bandwidth = page.get_by_test_id("result-bandwidth")
    expect(bandwidth).to_have_text(re.compile(r"^\d+\.\d\d Hz ± \d+\.\d\d Hz$"), timeout=60_000)
    frf = page.get_by_test_id("result-frf")
    expect(frf.locator("canvas")).to_be_visible()
    expect(frf).to_have_attribute("data-x-scale", "log")  # a Bode plot: frequency on a log axis
    card = page.get_by_test_id("test-result")
    # The verdict agrees with the warnings: "good" only when none lists a dip below 0.90.
    verdict = page.get_by_test_id("result-coherence").inner_text()
    warned = card.locator(".notice").all_inner_texts()
    if any("below 0.90" in w for w in warned):
        assert "below 0.90" in verdict or verdict.startswith("Too low"), (verdict, warned)
    # The file's name is the engineer's detail line; the controller's folders are never shown.
    expect(card.locator(".detail")).to_contain_text(re.compile(r"^File: [\w.-]+\.json$"))
    assert_plain(page, "test result")
    console.shot("41-engineering-test-result")

    result = _api_result(console)
    shown = float(bandwidth.inner_text().split(" Hz")[0])
    assert shown == pytest.approx(result["bandwidth_hz"], abs=0.005)
    # The integration test measures 8.2 Hz with this protocol over CAN (the papers: 6.8-9.6 Hz).
    assert 6.0 < shown < 11.0, shown
    assert result["sweep_stop_hz"] == 20.0
    # The test ends with the power stage off again.
    expect(page.get_by_role("button", name="Start torque bandwidth")).to_be_enabled()
