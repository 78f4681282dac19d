"""Browser end-to-end fixtures: a real backend (uvicorn, temp SQLite, demo accounts) on a free
loopback port, and Debian's chromium driven by playwright. Screenshots go to test-artifacts/e2e/."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest

from bench.browser import CHROMIUM, CHROMIUM_ARGS
from controller.settings import DEVICE_TORQUE_LIMIT_NM

REPO = Path(__file__).resolve().parents[2]
DIST = REPO / "frontend" / "dist" / "index.html"
ARTIFACTS = REPO / "test-artifacts" / "e2e"
DEMO_PASSWORD = "genu-demo-password-1"
#: The torque limit the shared stack's controller is configured for (GENU_TORQUE_LIMIT_NM): the
#: orthosis's design torque. The patient form offers it; a patient's record may only narrow it.
STACK_TORQUE_LIMIT_NM = DEVICE_TORQUE_LIMIT_NM
#: The demo accounts every e2e run starts with (username, role, display name).
DEMO_ACCOUNTS = (
    ("admin", "admin", "Ada Admin"),
    ("clinician", "clinician", "Dr. Clara Clinician"),
    ("trainee", "trainee", "Tom Trainee"),
)


_HERE = Path(__file__).parent


def _processes_needed(item: pytest.Item) -> int:
    """0: the backend alone; 1: `genu demo`'s own system; 2: the whole system (`stack`)."""
    names = getattr(item, "fixturenames", ())
    return 2 if "stack" in names else 1 if "demo" in names else 0


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The browser tests on the backend alone first, then the demo's, then those on the whole
    system: the package's `stack` (simulated EPOS and controller at their loop rate) starts at its
    first test and runs to the package's end, and on a 2-core machine it would take a third of the
    CPU from every test after it. The order within each group is kept (the stack's tests leave the
    device as they found it); the other packages' tests keep their places."""
    slots = [i for i, item in enumerate(items) if item.path.is_relative_to(_HERE)]
    ordered = sorted((items[i] for i in slots), key=_processes_needed)
    for i, item in zip(slots, ordered, strict=True):
        items[i] = item


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass(frozen=True)
class Backend:
    base_url: str
    db_path: Path
    demo_patient_id: int


def _need_browser_parts() -> None:
    if not CHROMIUM.exists():
        pytest.skip("Debian chromium is not installed (./scripts/setup --browser installs it)")
    if not DIST.exists():
        pytest.skip("the console is not built (cd frontend && npm ci && npm run build)")


def _start_account_creation(db_path: Path) -> subprocess.Popen[str]:
    """The demo accounts, made by `genu admin create` (backend.admin_cli.main) once per account, in
    one interpreter: three separate starts cost seconds on a loaded machine. Runs in the background
    while the rest of the stack starts; `_finish_account_creation` waits for it."""
    create = ("--db", str(db_path), "create", "--password-stdin")
    argvs = [[*create, "--username", u, "--role", r, "--display-name", d] for u, r, d in DEMO_ACCOUNTS]
    script = f"import sys\nfrom backend.admin_cli import main\nsys.exit(max([main(a) for a in {argvs!r}]))"
    proc = subprocess.Popen(
        [sys.executable, "-c", script],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=os.environ | {"GENU_DB_PATH": str(db_path)},
        cwd=REPO,
    )
    assert proc.stdin is not None
    proc.stdin.write((DEMO_PASSWORD + "\n") * len(DEMO_ACCOUNTS))
    proc.stdin.close()
    return proc


def _finish_account_creation(proc: subprocess.Popen[str]) -> None:
    assert proc.stdout is not None
    with proc.stdout:
        out = proc.stdout.read()
    if proc.wait(timeout=120) != 0:
        raise RuntimeError(f"genu admin create failed: {out}")


def login(client: httpx.Client, username: str) -> str:
    r = client.post("/api/auth/login", json={"username": username, "password": DEMO_PASSWORD})
    r.raise_for_status()
    return str(r.json()["csrf_token"])


def _seed_demo_patient(base_url: str, torque_limit_nm: float = 15.0, record_number: str = "DEMO-001") -> int:
    with httpx.Client(base_url=base_url, headers={"Origin": base_url}, timeout=10) as client:
        csrf = login(client, "clinician")
        r = client.post(
            "/api/patients",
            headers={"X-Genu-CSRF": csrf},
            json={
                "record_number": record_number,
                "first_name": "Dana",
                "last_name": "Demo",
                "birth_date": "1980-04-02",
                "sex": "female",
                "body_mass_kg": 70.0,
                "height_m": 1.70,
                "treated_side": "right",
                "diagnosis": "Post-stroke hemiparesis",
                "notes": "",
                "knee_min_deg": 0.0,
                "knee_max_deg": 95.0,
                "torque_limit_nm": torque_limit_nm,
                "is_demo": True,
            },
        )
        r.raise_for_status()
        return int(r.json()["id"])


def _wait_for_health(proc: subprocess.Popen[bytes], base_url: str, log_path: Path, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        if proc.poll() is not None:
            raise RuntimeError(f"backend exited with {proc.returncode}: {log_path.read_text()}")
        try:
            if httpx.get(f"{base_url}/api/health", timeout=1).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        if time.monotonic() > deadline:
            raise RuntimeError(f"backend did not answer /api/health within {timeout_s:.0f} s")
        time.sleep(0.2)


def _stop(proc: subprocess.Popen[bytes]) -> None:
    proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _start_backend(
    tmp: Path, env: dict[str, str], *, controller: bool, accounts: subprocess.Popen[str] | None = None
) -> tuple[subprocess.Popen[bytes], str]:
    db_path = tmp / "genu.sqlite"
    _finish_account_creation(accounts or _start_account_creation(db_path))
    port, viser_port = free_port(), free_port()
    log_path = tmp / "backend.log"
    argv = [sys.executable, str(Path(__file__).with_name("launch_backend.py")), str(db_path), str(port)]
    argv += [str(viser_port), *(["--controller"] if controller else [])]
    with log_path.open("w") as log:
        proc = subprocess.Popen(argv, cwd=REPO, stdout=log, stderr=subprocess.STDOUT, env=env)
    base_url = f"http://127.0.0.1:{port}"
    try:
        _wait_for_health(proc, base_url, log_path, 120.0)  # a loaded 2-core machine
    except RuntimeError:
        _stop(proc)
        raise
    return proc, base_url


@pytest.fixture(scope="package")
def backend(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Backend]:
    _need_browser_parts()
    tmp = tmp_path_factory.mktemp("genu-e2e")
    proc, base_url = _start_backend(tmp, dict(os.environ), controller=False)
    try:
        yield Backend(
            base_url=base_url, db_path=tmp / "genu.sqlite", demo_patient_id=_seed_demo_patient(base_url)
        )
    finally:
        _stop(proc)


@pytest.fixture(scope="package")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Backend]:
    """The whole system on the simulated orthosis, wired as `genu demo` wires it: simulated EPOS
    node (python-can-remote on loopback), controller process, backend with the controller link.
    One for all the browser tests (it takes tens of seconds to start): tests using it leave the device as
    they found it (no fault, the simulated patient held)."""
    _need_browser_parts()
    from controller.processes import genu_argv, port_open

    tmp = tmp_path_factory.mktemp("genu-stack")
    sim_port = free_port()
    endpoints = {name: f"tcp://127.0.0.1:{free_port()}" for name in ("COMMAND", "TELEMETRY", "ESTOP")}
    env = dict(os.environ)
    env |= {f"GENU_LINK_{name}_ENDPOINT": url for name, url in endpoints.items()}
    env |= {f"GENU_CONTROLLER_{name}_ENDPOINT": url for name, url in endpoints.items()}
    env |= {
        # The orthosis's design torque as its configured limit, as the walking integration tests
        # configure it: the simulated walker puts up to about 11 N·m on the orthosis on the browser
        # tests' schedules (8.2 with no stiffness; `genu bench walk`, docs/safety.md), within a
        # newton-metre of the 12 N·m trip of the 10 N·m default.
        "GENU_TORQUE_LIMIT_NM": f"{STACK_TORQUE_LIMIT_NM:g}",
        "GENU_SPRING": "3",
        "GENU_SIM_SPRING": "3",
        "GENU_SIM_CONTROL_ENDPOINT": f"tcp://127.0.0.1:{free_port()}",
    }
    children: list[subprocess.Popen[bytes]] = []
    accounts = _start_account_creation(tmp / "genu.sqlite")  # meanwhile, in the background
    try:
        with (tmp / "sim.log").open("w") as log:
            children.append(
                subprocess.Popen(
                    list(genu_argv("sim", "--port", str(sim_port))),
                    cwd=REPO,
                    env=env,
                    stdout=log,
                    stderr=subprocess.STDOUT,
                )
            )
        deadline = time.monotonic() + 120  # imports alone take tens of seconds on a loaded machine
        while not port_open(sim_port):
            if time.monotonic() > deadline or children[0].poll() is not None:
                raise RuntimeError(f"simulated EPOS did not start: {(tmp / 'sim.log').read_text()[-2000:]}")
            time.sleep(0.2)
        # The simulated unit's spring calibration, made once like a unit's factory calibration
        # (CEP 2015 sec. 3.1), as `genu demo` does before starting the controller.
        subprocess.run(
            [*genu_argv("characterize", "--quiet", "--spring", "3", "spring"),
             "--calibration-dir", str(tmp / "calibration"), "--dwell-s", "0.5"],
            cwd=REPO, env=env, check=True, capture_output=True, timeout=120,
        )  # fmt: skip
        controller_env = env | {
            "GENU_CAN_INTERFACE": "remote",
            "GENU_CAN_CHANNEL": f"ws://127.0.0.1:{sim_port}/",
            "GENU_CALIBRATION_DIR": str(tmp / "calibration"),
        }
        with (tmp / "controller.log").open("w") as log:
            children.append(
                subprocess.Popen(
                    list(genu_argv("controller")),
                    cwd=REPO,
                    env=controller_env,
                    stdout=log,
                    stderr=subprocess.STDOUT,
                )
            )
        proc, base_url = _start_backend(tmp, env, controller=True, accounts=accounts)
        children.append(proc)
        if children[1].poll() is not None:
            log = (tmp / "controller.log").read_text()[-2000:]
            raise RuntimeError(f"the controller exited with {children[1].returncode}: {log}")
        # Within the controller's configured torque limit (ControllerSettings), which it enforces.
        patient_id = _seed_demo_patient(base_url, torque_limit_nm=8.0)
        yield Backend(base_url=base_url, db_path=tmp / "genu.sqlite", demo_patient_id=patient_id)
    finally:
        if accounts.poll() is None:
            accounts.kill()
            accounts.wait()
        for child in reversed(children):  # backend first, then controller, then the simulated drive
            _stop(child)


@pytest.fixture(scope="package")
def browser() -> Iterator[Any]:
    _need_browser_parts()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture
def page(browser: Any, backend: Backend) -> Iterator[Any]:
    context = browser.new_context(viewport={"width": 1280, "height": 800}, base_url=backend.base_url)
    pg = context.new_page()
    pg.set_default_timeout(10_000)
    try:
        yield pg
    finally:
        context.close()


@dataclass
class Console:
    """The page plus the steps every console test repeats."""

    page: Any
    backend: Backend
    password: str = DEMO_PASSWORD

    def shot(self, name: str) -> Path:
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        path = ARTIFACTS / f"{name}.png"
        self.page.screenshot(path=str(path), full_page=True)
        return path

    def sign_in(self, username: str = "clinician") -> None:
        self.page.goto("/")
        self.page.get_by_label("User name").fill(username)
        self.page.get_by_label("Password").fill(DEMO_PASSWORD)
        self.page.get_by_role("button", name="Sign in").click()
        landing = "Accounts" if username == "admin" else "Patients"
        self.page.get_by_role("heading", name=landing, exact=True).wait_for()


@pytest.fixture
def seed_patient(backend: Backend) -> Callable[[str], int]:
    """Create a demo patient of a test's own (by record number) on the e2e backend."""
    return lambda record_number: _seed_demo_patient(backend.base_url, record_number=record_number)


@pytest.fixture
def console(page: Any, backend: Backend) -> Console:
    return Console(page, backend)


@pytest.fixture
def stack_console(browser: Any, stack: Backend) -> Iterator[Console]:
    context = browser.new_context(viewport={"width": 1280, "height": 800}, base_url=stack.base_url)
    pg = context.new_page()
    pg.set_default_timeout(15_000)
    try:
        yield Console(pg, stack)
    finally:
        context.close()
