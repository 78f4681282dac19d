"""Login, cookies, CSRF, throttling, idle timeout, and no default accounts."""

from __future__ import annotations

from pathlib import Path

from backend.app import create_app
from backend.context import CSRF_HEADER, SESSION_COOKIE, Role
from backend.settings import BackendSettings


def test_fresh_database_has_no_account(tmp_path: Path) -> None:
    app = create_app(BackendSettings(db_path=tmp_path / "g.sqlite"), pump=False)
    assert app.state.services.store.query_all("SELECT * FROM accounts") == []
    app.state.services.store.close()


def test_login_sets_httponly_strict_cookie_and_returns_csrf(env) -> None:
    client = env.client()
    response = client.post("/api/auth/login", json={"username": "clinician", "password": env.password})
    assert response.status_code == 200
    body = response.json()
    assert body["user"]["role"] == "clinician" and len(body["csrf_token"]) > 20
    cookie = response.headers["set-cookie"]
    assert f"{SESSION_COOKIE}=" in cookie and "HttpOnly" in cookie and "SameSite=strict" in cookie
    me = client.get("/api/auth/me")
    assert me.status_code == 200 and me.json()["csrf_token"] == body["csrf_token"]
    # The server keeps only a hash of the cookie value.
    token = client.cookies[SESSION_COOKIE]
    stored = env.svc.store.query_all("SELECT token_sha256 FROM auth_sessions")
    assert token not in {r["token_sha256"] for r in stored}


def test_bad_password_is_401_and_unauthenticated_is_401(env) -> None:
    client = env.client()
    assert (
        client.post("/api/auth/login", json={"username": "clinician", "password": "nope"}).status_code == 401
    )
    assert client.post("/api/auth/login", json={"username": "ghost", "password": "nope"}).status_code == 401
    assert client.get("/api/patients").status_code == 401


def test_throttling_after_repeated_failures_then_recovers(env) -> None:
    client = env.client()
    limit = env.svc.settings.login_max_failures
    for _ in range(limit):
        assert (
            client.post("/api/auth/login", json={"username": "trainee", "password": "x"}).status_code == 401
        )
    throttled = client.post("/api/auth/login", json={"username": "trainee", "password": env.password})
    assert throttled.status_code == 429 and "Retry-After" in throttled.headers
    env.clock.advance(env.svc.settings.login_lockout_s + 1)
    assert (
        client.post("/api/auth/login", json={"username": "trainee", "password": env.password}).status_code
        == 200
    )


def test_state_change_needs_csrf_header_and_same_origin(env) -> None:
    client = env.client(Role.CLINICIAN)
    token = client.headers.pop(CSRF_HEADER)
    assert client.post("/api/patients", json={}).status_code == 403
    client.headers[CSRF_HEADER] = "wrong"
    assert client.post("/api/patients", json={}).status_code == 403
    client.headers[CSRF_HEADER] = token
    evil = client.post("/api/patients", json={}, headers={"Origin": "http://evil.example"})
    assert evil.status_code == 403 and "cross-origin" in evil.json()["detail"]
    same = client.post("/api/patients", json={}, headers={"Origin": "http://testserver"})
    assert same.status_code == 422  # passed the CSRF checks, failed validation
    assert (
        client.post(
            "/api/auth/login",
            json={"username": "clinician", "password": env.password},
            headers={"Origin": "http://evil.example"},
        ).status_code
        == 403
    )


def test_idle_timeout_ends_the_session(env) -> None:
    client = env.client(Role.CLINICIAN)
    env.clock.advance(env.svc.settings.session_idle_timeout_s - 10)
    assert client.get("/api/auth/me").status_code == 200  # activity refreshes the session
    env.clock.advance(env.svc.settings.session_idle_timeout_s - 10)
    assert client.get("/api/auth/me").status_code == 200
    env.clock.advance(env.svc.settings.session_idle_timeout_s + 1)
    expired = client.get("/api/auth/me")
    assert expired.status_code == 401 and "expired" in expired.json()["detail"]


def test_logout_invalidates_the_cookie(env) -> None:
    client = env.client(Role.TRAINEE)
    cookie = client.cookies[SESSION_COOKIE]
    assert client.post("/api/auth/logout").status_code == 200
    client.cookies.set(SESSION_COOKIE, cookie)
    assert client.get("/api/auth/me").status_code == 401


def test_deactivated_account_cannot_log_in(env) -> None:
    admin = env.client(Role.ADMIN)
    victim = env.client(Role.CLINICIAN)
    account_id = victim.get("/api/auth/me").json()["user"]["id"]
    assert admin.patch(f"/api/accounts/{account_id}", json={"active": False}).status_code == 200
    assert victim.get("/api/auth/me").status_code == 401
    fresh = env.client()
    assert (
        fresh.post("/api/auth/login", json={"username": "clinician", "password": env.password}).status_code
        == 401
    )


def test_one_users_failures_do_not_lock_out_the_others(env) -> None:
    client = env.client()
    for _ in range(env.svc.settings.login_max_failures):
        client.post("/api/auth/login", json={"username": "trainee", "password": "wrong"})
    assert (
        client.post("/api/auth/login", json={"username": "trainee", "password": env.password}).status_code
        == 429
    )
    # Same address, another account: still allowed (the address limit is higher).
    assert (
        client.post("/api/auth/login", json={"username": "clinician", "password": env.password}).status_code
        == 200
    )
    for i in range(env.svc.settings.login_max_failures * 4):
        client.post("/api/auth/login", json={"username": f"guess{i}", "password": "wrong"})
    assert (
        client.post("/api/auth/login", json={"username": "admin", "password": env.password}).status_code
        == 429
    )
