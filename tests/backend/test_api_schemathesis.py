"""Property-based requests from the OpenAPI schema (schemathesis, every check it has), valid and
invalid, as a clinician and as a trainee, then its stateful phase: no request may crash the server,
every answer conforms to the schema, valid input is accepted and invalid input refused."""

from __future__ import annotations

import pytest
import schemathesis
from hypothesis import HealthCheck, Phase, given, settings
from schemathesis import GenerationMode
from schemathesis.checks import CHECKS, load_all_checks
from schemathesis.specs.openapi.checks import positive_data_acceptance

from backend.context import CSRF_HEADER, SESSION_COOKIE, Role

#: Examples per operation and generation mode; fewer as a trainee (most answers are 403 or 404).
EXAMPLES_PER_OPERATION = {Role.CLINICIAN: 5, Role.TRAINEE: 3}
STATEFUL_EXAMPLES = 5
#: Operations that answer 503 (declared) when no 3D knee view runs, as in these tests.
_NEEDS_3D_VIEW = ("/api/viser", "/api/sessions/{session_id}/replay")
#: Would end the login (or change the password) that the other cases use.
_SKIPPED = ("/api/auth/logout", "/api/auth/password")
#: Rules across fields, or against today's date, that OpenAPI cannot state (every one-field rule is
#: in the schema): phases must meet and end after they start, an equilibrium reference needs its
#: angle, knee_min_deg < knee_max_deg, a birth date lies in the past, a torque signal matches its
#: mode. A schema-valid body may still be refused there, with 422 naming the rule.
_CROSS_FIELD_RULES = (
    "/api/patients",
    "/api/patients/{patient_id}",
    "/api/patients/{patient_id}/schedules",
    "/api/schedules/{schedule_id}/versions",
    "/api/sessions",
    "/api/characterization/tests",
)


def _auth(env, role: Role) -> dict:  # type: ignore[no-untyped-def,type-arg]
    client = env.client(role)
    return {
        "headers": {CSRF_HEADER: client.headers[CSRF_HEADER]},
        "cookies": {SESSION_COOKIE: client.cookies[SESSION_COOKIE]},
    }


def _seed(env) -> None:  # type: ignore[no-untyped-def]
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client, is_demo=True)
    client.post(f"/api/patients/{patient['id']}/schedules", json={"name": "s", "phases": env.phases()})
    client.post(
        "/api/sessions", json={"patient_id": patient["id"], "mode": "transparent", "device": "simulated"}
    )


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


@pytest.mark.parametrize("role", [Role.CLINICIAN, Role.TRAINEE])
def test_generated_requests_pass_every_check(env, role: Role) -> None:
    load_all_checks()
    checks = CHECKS.get_all()
    _seed(env)
    auth = _auth(env, role)
    schema = schemathesis.openapi.from_asgi("/openapi.json", env.app)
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


def test_the_stateful_phase_passes_every_check(env) -> None:
    _seed(env)
    auth = _auth(env, Role.CLINICIAN)
    schema = schemathesis.openapi.from_asgi("/openapi.json", env.app)
    schema = schema.exclude(path=list(_SKIPPED))
    machine = schema.as_state_machine()
    answered: list[int] = []

    class Machine(machine):  # type: ignore[misc,valid-type]
        def get_call_kwargs(self, case):  # type: ignore[no-untyped-def]
            return auth

        def validate_response(self, response, case, additional_checks=None, **kwargs):  # type: ignore[no-untyped-def]
            answered.append(response.status_code)
            if case.path.startswith(_NEEDS_3D_VIEW) and response.status_code == 503:
                return
            excluded = [positive_data_acceptance] if case.path in _CROSS_FIELD_RULES else []
            load_all_checks()
            case.validate_response(response, checks=CHECKS.get_all(), excluded_checks=excluded)

    Machine.run(
        settings=settings(
            max_examples=STATEFUL_EXAMPLES,
            deadline=None,
            database=None,
            suppress_health_check=list(HealthCheck),
            stateful_step_count=4,
        )
    )
    assert len(answered) >= STATEFUL_EXAMPLES and any(200 <= code < 300 for code in answered)
