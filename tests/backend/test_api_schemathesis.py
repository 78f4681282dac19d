"""Property-based requests from the OpenAPI schema (schemathesis): no request may crash the server."""

from __future__ import annotations

import schemathesis
from hypothesis import HealthCheck, Phase, given, settings

from backend.context import CSRF_HEADER, SESSION_COOKIE, Role

EXAMPLES_PER_OPERATION = 8


def test_generated_requests_never_cause_a_server_error(env) -> None:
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
    crashes: list[str] = []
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
                crashes.append(f"{case.method} {case.formatted_path} body={case.body!r}: {exc!r}")
                return
            # Declared refusals: simulator commands the link lacks (501), no 3D view running (503).
            allowed_5xx = (
                {501} if case.path.startswith("/api/sim/") else {503} if case.path == "/api/viser" else set()
            )
            if response.status_code >= 500 and response.status_code not in allowed_5xx:
                crashes.append(
                    f"{case.method} {case.formatted_path}: {response.status_code} {response.text[:200]}"
                )

        check()
    assert operations >= 40
    assert crashes == []
