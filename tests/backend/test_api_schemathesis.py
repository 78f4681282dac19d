"""Property-based requests from the OpenAPI schema (schemathesis, every check it has), valid and
invalid, as a clinician and as a trainee, then its stateful phase as each: no request may crash the
server, every answer conforms to the schema, valid input is accepted and invalid input refused.

Against the backend as a separate process (tests/backend/launch_backend.py: the app `genu serve`
runs, under uvicorn on a free loopback port, a real SQLite file, the suite's stand-in for the
controller link, no 3D view), over real HTTP."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import httpx
import pytest
import schemathesis
from hypothesis import HealthCheck, Phase, given, settings
from schemathesis import GenerationMode
from schemathesis.checks import CHECKS, load_all_checks
from schemathesis.specs.openapi.checks import positive_data_acceptance

from backend.accounts import create_account
from backend.context import CSRF_HEADER, SESSION_COOKIE, Role
from backend.db import Store
from backend.settings import BackendSettings
from controller.processes import free_ports
from tests.backend.conftest import PASSWORD, PHASES, patient_body

#: Examples per operation and generation mode; fewer as a trainee (most answers are 403 or 404).
#: The module's run time is `pytest --durations` (its figures and load are in the commit message).
EXAMPLES_PER_OPERATION = {Role.CLINICIAN: 3, Role.TRAINEE: 2}
STATEFUL_EXAMPLES = 3
#: Operations that answer 503 (declared) when no 3D knee view runs, as in these tests.
_NEEDS_3D_VIEW = ("/api/viser", "/api/sessions/{session_id}/replay")
#: Would end the login (or change the password) that the other cases use.
_SKIPPED = ("/api/auth/logout", "/api/auth/password")
#: Where a schema-valid body may still be refused (422 naming the rule), so schemathesis's "valid
#: data is accepted" check is off for positive cases there; every other check stays on, and every
#: one-field rule is in the schema. Each for a rule OpenAPI cannot state:
_CROSS_FIELD_RULES: dict[str, str] = {
    "/api/patients": "knee_min_deg < knee_max_deg (two fields); birth_date in the past (today's date)",
    "/api/patients/{patient_id}": "the same rules, between the changed fields and the stored ones",
    "/api/patients/{patient_id}/schedules": "phases meet and each ends after it starts (across items);"
    " an equilibrium reference needs its angle (one field's presence depends on another's value)",
    "/api/schedules/{schedule_id}/versions": "the same phase rules as a new schedule",
    "/api/sessions": "a torque signal must match the session's mode; the patient must exist (stored state)",
    "/api/characterization/tests": "each test's parameters depend on its kind and stay within the"
    " drive's limits stored for the device (stored state)",
}


@dataclass(frozen=True)
class Served:
    base_url: str

    def auth(self, role: Role) -> dict[str, Any]:
        """Headers and cookies of a fresh sign-in as `role`, for every generated request."""
        with httpx.Client(base_url=self.base_url, timeout=60) as client:
            answer = client.post("/api/auth/login", json={"username": role.value, "password": PASSWORD})
            assert answer.status_code == 200, answer.text
            return {
                "headers": {CSRF_HEADER: answer.json()["csrf_token"]},
                "cookies": {SESSION_COOKIE: client.cookies[SESSION_COOKIE]},
            }


def _seed(base_url: str, auth: dict[str, Any]) -> None:
    """A demo patient with a schedule and a session, so that ids in paths can name something."""
    with httpx.Client(base_url=base_url, timeout=60, **auth) as client:
        patient = client.post("/api/patients", json=patient_body(is_demo=True))
        assert patient.status_code == 201, patient.text
        pid = patient.json()["id"]
        client.post(f"/api/patients/{pid}/schedules", json={"name": "s", "phases": PHASES})
        client.post("/api/sessions", json={"patient_id": pid, "mode": "transparent", "device": "simulated"})


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    tmp = tmp_path_factory.mktemp("genu-schemathesis")
    db_path = tmp / "genu.sqlite"
    store = Store(db_path, BackendSettings.model_fields["migrations_dir"].default)
    with store.write() as db:
        for role in Role:
            create_account(db, username=role.value, display_name=role.value.title(), role=role,
                           password=PASSWORD, now=time.time())  # fmt: skip
    store.close()
    (port,) = free_ports(1)
    argv = [sys.executable, "-m", "tests.backend.launch_backend", str(db_path), str(port)]
    with (tmp / "serve.log").open("wb") as log:
        proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT)
    base_url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 120.0  # a loaded machine starts it slowly
        while True:
            try:
                if httpx.get(f"{base_url}/api/health", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            assert proc.poll() is None, (tmp / "serve.log").read_text()
            assert time.monotonic() < deadline, "the backend did not answer within 120 s"
            time.sleep(0.2)
        served = Served(base_url)
        _seed(base_url, served.auth(Role.CLINICIAN))
        yield served
    finally:
        proc.terminate()
        proc.wait(timeout=20)


def _excluded(path: str, mode: GenerationMode) -> list:  # type: ignore[type-arg]
    return (
        [positive_data_acceptance] if mode is GenerationMode.POSITIVE and path in _CROSS_FIELD_RULES else []
    )


def _describe(case, response, exc: BaseException) -> str:  # type: ignore[no-untyped-def]
    lines = [line.strip() for line in str(exc).splitlines() if line.strip().startswith("- ")]
    return f"{case.method} {case.formatted_path}: {response.status_code} {response.text[:120]} -- {lines[:2]}"


def _run(operation, mode, auth, checks, problems, examples: int) -> None:  # type: ignore[no-untyped-def]
    excluded = _excluded(operation.path, mode)

    @settings(
        max_examples=examples,
        deadline=None,
        database=None,
        suppress_health_check=list(HealthCheck),
        phases=[Phase.explicit, Phase.generate],
    )
    @given(case=operation.as_strategy(generation_mode=mode))
    def check(case) -> None:  # type: ignore[no-untyped-def]
        try:
            response = case.call(**auth)
        except Exception as exc:  # the test client re-raises what the app raised
            problems.append(f"{case.method} {case.formatted_path} body={case.body!r}: {exc!r}")
            return
        if case.path.startswith(_NEEDS_3D_VIEW) and response.status_code == 503:
            return  # declared: no 3D view runs in these tests
        try:
            case.validate_response(response, checks=checks, excluded_checks=excluded)
        except (Exception, BaseExceptionGroup) as exc:
            problems.append(_describe(case, response, exc))

    try:
        check()
    except Exception as exc:
        if type(exc).__name__ != "Unsatisfiable":  # no invalid form of a parameterless operation
            raise


def _schema(served: Served) -> Any:
    return schemathesis.openapi.from_url(f"{served.base_url}/openapi.json")


@pytest.mark.parametrize("role", [Role.CLINICIAN, Role.TRAINEE])
def test_generated_requests_pass_every_check(served: Served, role: Role) -> None:
    load_all_checks()
    checks = CHECKS.get_all()
    auth = served.auth(role)
    schema = _schema(served)
    problems: list[str] = []
    operations = 0
    for result in schema.get_all_operations():
        operation = result.ok()
        if operation.path in _SKIPPED:
            continue
        operations += 1
        for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):
            _run(operation, mode, auth, checks, problems, EXAMPLES_PER_OPERATION[role])
    assert operations >= 40
    assert problems == [], "\n".join(problems[:40])


@pytest.mark.parametrize("role", [Role.CLINICIAN, Role.TRAINEE])
def test_the_stateful_phase_passes_every_check(served: Served, role: Role) -> None:
    auth = served.auth(role)
    schema = _schema(served).exclude(path=list(_SKIPPED))
    machine = schema.as_state_machine()
    answered: list[int] = []
    problems: list[str] = []

    class Machine(machine):  # type: ignore[misc,valid-type]
        def get_call_kwargs(self, case):  # type: ignore[no-untyped-def]
            return auth

        def validate_response(self, response, case, additional_checks=None, **kwargs):  # type: ignore[no-untyped-def]
            answered.append(response.status_code)
            if case.path.startswith(_NEEDS_3D_VIEW) and response.status_code == 503:
                return
            excluded = [positive_data_acceptance] if case.path in _CROSS_FIELD_RULES else []
            load_all_checks()
            try:
                case.validate_response(response, checks=CHECKS.get_all(), excluded_checks=excluded)
            except (Exception, BaseExceptionGroup) as exc:
                problems.append(_describe(case, response, exc))

    Machine.run(
        settings=settings(
            max_examples=STATEFUL_EXAMPLES,
            deadline=None,
            database=None,
            # The same sequences every run: drawn at random, a trainee's few steps were now and then
            # all refused (403/404), and the run said nothing of the API; derandomized, a change
            # to the schema still draws new ones.
            derandomize=True,
            suppress_health_check=list(HealthCheck),
            stateful_step_count=4,
        )
    )
    assert problems == [], "\n".join(problems[:40])
    assert len(answered) >= STATEFUL_EXAMPLES and any(200 <= code < 300 for code in answered)
