"""`genu demo` as `./scripts/demo` runs it (launcher/demo.py: simulated EPOS with its walking
patient, controller, backend), driven in a real browser: the one-time login printed at the start,
the header naming the simulated patient, and a first session with the form's defaults on the demo
patient in which the simulated patient walks the knee through a gait's range. Ctrl-C stops it all."""

from __future__ import annotations

import re
import signal
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from playwright.sync_api import expect

from controller.processes import genu_argv
from launcher.demo import DEMO_BEHAVIOUR, DEMO_PATIENTS
from tests.e2e.conftest import REPO, free_port
from tests.e2e.console_steps import fact, number, start_and_wait_running
from tests.e2e.plain_words import assert_plain

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

#: What `genu demo` prints once everything runs: the console's address, then one line per login.
READY = re.compile(r"Genu is running on the simulated orthosis:\s+(http://127\.0\.0\.1:\d+)/")
LOGIN = re.compile(r"^\s+(\w+)\s+user (\S+)\s+password (\S+)$", re.MULTILINE)
#: Normal gait flexes the knee by about 60° in swing (CEP 2015 Fig. 18); a held leg moves 0°.
GAIT_RANGE_DEG = 30.0
#: Two of the walker's 3 s gait cycles (controller/plant/patient.py WalkerParameters).
WATCH_S = 6.0


@dataclass(frozen=True)
class Demo:
    base_url: str
    #: role -> (username, one-time password), as printed.
    logins: dict[str, tuple[str, str]]
    proc: subprocess.Popen[str]
    output: Path


@pytest.fixture
def demo(tmp_path: Path) -> Iterator[Demo]:
    output = tmp_path / "demo.out"
    argv = genu_argv("demo", "--port", str(free_port()), "--data-dir", str(tmp_path / "demo"))
    with output.open("w") as out:
        proc = subprocess.Popen(argv, cwd=REPO, stdout=out, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 180  # the spring calibration and three starts, on 2 busy cores
        while not (ready := READY.search(text := output.read_text())) or "Press Ctrl-C" not in text:
            assert proc.poll() is None, f"genu demo exited with {proc.returncode}: {text[-3000:]}"
            assert time.monotonic() < deadline, f"genu demo did not come up: {text[-3000:]}"
            time.sleep(0.3)
        logins = {role: (user, password) for role, user, password in LOGIN.findall(text)}
        yield Demo(ready.group(1), logins, proc, output)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)  # Ctrl-C, as the demo's user stops it
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def _sign_in_once(page: Any, username: str, one_time: str) -> None:
    """The printed password works once: the console asks for one of the user's own first."""
    page.goto("/")
    page.get_by_label("User name").fill(username)
    page.get_by_label("Password").fill(one_time)
    page.get_by_role("button", name="Sign in").click()
    expect(page.get_by_role("heading", name="Choose your own password")).to_be_visible()
    page.get_by_label("Current password").fill(one_time)
    mine = "my own clinic password 7"
    page.get_by_label("New password", exact=True).fill(mine)
    page.get_by_label("New password again").fill(mine)
    page.get_by_role("button", name="Save and continue").click()
    expect(page.get_by_role("heading", name="Patients", exact=True)).to_be_visible(timeout=15_000)


def test_the_demo_patient_walks_and_the_header_says_so(browser: Any, demo: Demo) -> None:
    context = browser.new_context(viewport={"width": 1366, "height": 768}, base_url=demo.base_url)
    page = context.new_page()
    page.set_default_timeout(15_000)
    try:
        _sign_in_once(page, *demo.logins["clinician"])
        # The header names the simulated patient the demo set (launcher/demo.py DEMO_BEHAVIOUR).
        assert DEMO_BEHAVIOUR.value == "walker"
        expect(page.get_by_test_id("sim-patient")).to_have_text("· patient: walking")
        ana = DEMO_PATIENTS[0]
        page.get_by_role("link", name=re.compile(f"{ana['last_name']}, {ana['first_name']}")).click()
        page.get_by_role("link", name="Start a session").click()
        expect(page.get_by_role("heading", name="New session")).to_be_visible()
        page.get_by_role("button", name="Prepare session").click()  # every default: transparent
        start_and_wait_running(page)
        state = page.get_by_test_id("session-state")
        page.wait_for_timeout(WATCH_S * 1000)  # two gait cycles of walking, not a wait for a state
        expect(page.locator(".live .stop-banner")).to_have_count(0)  # no protective stop
        expect(page.get_by_test_id("sim-patient")).to_have_text("· patient: walking")
        assert_plain(page, "demo's live session")
        page.get_by_role("button", name="Finish").click()
        finish = page.get_by_role("dialog", name="Finish the session?")
        finish.get_by_role("button", name="Finish session").click()
        expect(state).to_have_attribute("data-state", "stopped")
        # The knee's range over the session, from its recording (the review's metrics): a gait's.
        page.get_by_role("link", name="Review", exact=True).click()
        metrics = page.get_by_test_id("metrics")
        expect(metrics.locator("dt:text-is('Knee range of motion') + dd")).to_have_text(re.compile(r"°"))
        rom = fact(page, metrics, "Knee range of motion")
        assert number(rom.split(" (")[0], "°") >= GAIT_RANGE_DEG, rom
    finally:
        context.close()
    demo.proc.send_signal(signal.SIGINT)
    assert demo.proc.wait(timeout=30) == 0, demo.output.read_text()[-3000:]
    assert "genu demo: stopped." in demo.output.read_text()
