"""Security headers, the request body limit and 405 with Allow, on the real app."""

from __future__ import annotations

from pathlib import Path

from fastapi.testclient import TestClient

from backend.app import create_app
from backend.context import Role
from tests.backend.conftest import settings_for


def test_every_answer_carries_the_security_headers(env) -> None:
    client = env.client(Role.CLINICIAN)
    for response in (client.get("/api/health"), client.get("/api/patients"), client.get("/api/nothing")):
        csp = response.headers["content-security-policy"]
        assert "frame-ancestors 'self'" in csp and "script-src 'self';" in csp and "object-src 'none'" in csp
        assert "unsafe-inline" not in csp and "unsafe-eval" not in csp
        assert response.headers["x-content-type-options"] == "nosniff"
        assert response.headers["x-frame-options"] == "SAMEORIGIN"
        assert response.headers["referrer-policy"] == "same-origin"
        assert "strict-transport-security" not in response.headers  # plain HTTP: no HSTS


def test_hsts_and_secure_cookie_under_tls(tmp_path: Path) -> None:
    settings = settings_for(tmp_path, tls_cert_path=tmp_path / "c.pem", tls_key_path=tmp_path / "k.pem")
    app = create_app(settings, pump=False)
    from backend.accounts import create_account

    with app.state.services.store.write() as db:
        create_account(db, username="clin", display_name="C", role=Role.CLINICIAN,
                       password="violet-harbour-lantern-42", now=0.0)  # fmt: skip
    client = TestClient(app, base_url="https://testserver")
    assert client.get("/api/health").headers["strict-transport-security"].startswith("max-age=")
    login = client.post("/api/auth/login", json={"username": "clin", "password": "violet-harbour-lantern-42"})
    assert "Secure" in login.headers["set-cookie"]
    app.state.services.store.close()


def test_a_body_over_the_limit_is_refused_before_any_work(env) -> None:
    client = env.client(Role.CLINICIAN)
    limit = env.svc.settings.max_request_body_bytes
    big = {**env.patient_body(), "notes": "x" * (limit + 10)}
    response = client.post("/api/patients", json=big)
    assert response.status_code == 413 and "max_request_body_bytes" in response.json()["detail"]

    def chunks():  # type: ignore[no-untyped-def]  # no Content-Length: the limit counts what streams in
        yield b'{"notes": "'
        for _ in range(limit // 1000 + 2):
            yield b"x" * 1000
        yield b'"}'

    streamed = client.post("/api/patients", content=chunks(), headers={"content-type": "application/json"})
    assert streamed.status_code == 413
    assert env.svc.store.query_all("SELECT * FROM patients") == []


def test_unsupported_methods_under_api_are_405_with_allow(env) -> None:
    client = env.client(Role.CLINICIAN)
    response = client.delete("/api/patients")
    assert response.status_code == 405 and set(response.headers["allow"].split(", ")) == {
        "GET",
        "HEAD",
        "POST",
    }
    response = client.put("/api/patients/1")
    assert response.status_code == 405 and "PATCH" in response.headers["allow"]
    assert client.get("/api/no-such-thing").status_code == 404  # no route at all: still 404


def test_api_docs_are_off_unless_enabled(tmp_path: Path) -> None:
    off = create_app(settings_for(tmp_path / "off"), pump=False)
    assert TestClient(off).get("/docs").status_code == 404
    on = create_app(settings_for(tmp_path / "on", api_docs=True), pump=False)
    assert TestClient(on).get("/docs").status_code == 200
    for app in (off, on):
        app.state.services.store.close()


def test_the_3d_view_address_needs_a_login(env) -> None:
    assert env.client().get("/api/viser").status_code == 401
