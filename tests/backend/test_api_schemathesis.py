"""Property-based requests from the OpenAPI schema (schemathesis): no request may crash the server,
and every response conforms to the schema (declared status code, content type, body shape)."""

from __future__ import annotations

import schemathesis
from hypothesis import HealthCheck, Phase, given, settings
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from backend.context import CSRF_HEADER, SESSION_COOKIE, Role

EXAMPLES_PER_OPERATION = 8
#: Operations that answer 503 (declared) when no 3D knee view runs, as in these tests.
_NEEDS_3D_VIEW = ("/api/viser", "/api/sessions/{session_id}/replay")
CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance]


def test_generated_requests_never_cause_a_server_error_and_conform(env) -> None:
    client = env.client(Role.CLINICIAN)
    patient = env.create_patient(client, is_demo=True)
    client.post(f"/api/patients/{patient['id']}/schedules", json={"name": "s", "phases": env.phases()})
    client.post(
        "/api/sessions", json={"patient_id": patient["id"], "mode": "transparent", "device": "simulated"}
    )
    auth = {
        "headers": {CSRF_HEADER: client.headers[CSRF_HEADER]},
        "cookies": {SESSION_COOKIE: client.cookies[SESSION_COOKIE]},
    }
    schema = schemathesis.openapi.from_asgi("/openapi.json", env.app)
    problems: list[str] = []
    operations = 0
    for result in schema.get_all_operations():
        operation = result.ok()
        if operation.path == "/api/auth/logout":
            continue  # would end the login the other cases use
        operations += 1

        @settings(
            max_examples=EXAMPLES_PER_OPERATION,
            deadline=None,
            database=None,
            suppress_health_check=list(HealthCheck),
            phases=[Phase.explicit, Phase.generate],
        )
        @given(case=operation.as_strategy())
        def check(case) -> None:  # type: ignore[no-untyped-def]
            try:
                response = case.call(**auth)
            except Exception as exc:  # the test client re-raises what the app raised
                problems.append(f"{case.method} {case.formatted_path} body={case.body!r}: {exc!r}")
                return
            if case.path.startswith(_NEEDS_3D_VIEW) and response.status_code == 503:
                return  # declared: no 3D view runs in these tests
            try:
                case.validate_response(response, checks=CHECKS)
            except (Exception, BaseExceptionGroup) as exc:  # a failed check: report them all
                problems.append(
                    f"{case.method} {case.formatted_path}: {response.status_code} {response.text[:160]}"
                    f" -- {str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__}"
                )

        check()
    assert operations >= 40
    assert problems == [], "\n".join(problems[:40])
