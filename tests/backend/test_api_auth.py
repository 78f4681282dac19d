"""Login, cookies, CSRF, throttling, idle timeout, and no default accounts."""

from __future__ import annotations

from pathlib import Path

from argon2 import PasswordHasher
from fastapi.testclient import TestClient

from backend.accounts import create_account
from backend.app import create_app
from backend.context import CSRF_HEADER, SESSION_COOKIE, Role
from backend.settings import BackendSettings
from backend.throttle import ADDRESS_FACTOR
from tests.backend.conftest import PASSWORD, FakeClock, settings_for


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


def _attempt(client, username: str, password: str) -> int:
    return int(client.post("/api/auth/login", json={"username": username, "password": password}).status_code)


def test_throttling_grows_the_delay_and_never_locks_out(env) -> None:
    client = env.client()
    free = env.svc.settings.login_free_failures
    for _ in range(free):
        assert _attempt(client, "trainee", "wrong") == 401
    throttled = client.post("/api/auth/login", json={"username": "trainee", "password": env.password})
    assert throttled.status_code == 429 and throttled.headers["Retry-After"] == "1"
    delays = []
    for _ in range(10):  # the guesser waits each delay out, then fails again
        wait_s = env.svc.throttle.retry_after_s(*env.svc.throttle.keys("trainee", "testclient"))
        delays.append(wait_s)
        env.clock.advance(wait_s)
        assert _attempt(client, "trainee", "wrong") == 401
    assert delays[:6] == [1.0, 2.0, 4.0, 8.0, 16.0, 32.0]  # doubling ...
    assert max(delays) == env.svc.settings.login_max_delay_s  # ... up to the cap: slowed, not locked
    env.clock.advance(env.svc.settings.login_max_delay_s)
    assert _attempt(client, "trainee", env.password) == 200


def test_guesses_at_one_address_do_not_delay_the_real_user_at_another(env) -> None:
    attacker = TestClient(env.app, client=("203.0.113.9", 4000))
    for _ in range(8):
        attacker.post("/api/auth/login", json={"username": "clinician", "password": "wrong"})
    assert _attempt(attacker, "clinician", env.password) == 429
    user = TestClient(env.app, client=("192.0.2.20", 4000))
    assert _attempt(user, "clinician", env.password) == 200


def test_an_address_guessing_many_accounts_is_slowed_and_a_success_does_not_reset_it(env) -> None:
    client = env.client()
    free = env.svc.settings.login_free_failures * ADDRESS_FACTOR
    for i in range(free):
        assert _attempt(client, f"guess{i}", "wrong") == 401
    assert _attempt(client, "guess-next", "wrong") == 429
    env.clock.advance(1.0)
    assert _attempt(client, "admin", env.password) == 200  # a valid account of the guesser's ...
    assert _attempt(client, "guess-more", "wrong") == 401
    assert _attempt(client, "guess-again", "wrong") == 429  # ... does not reset the address's count


def test_unknown_and_inactive_accounts_cost_the_same_argon2_verification(env, monkeypatch) -> None:
    import backend.passwords as passwords

    verified: list[str] = []

    class CountingHasher(PasswordHasher):
        def verify(self, hash, password):  # type: ignore[no-untyped-def]
            verified.append(hash)
            return super().verify(hash, password)

    hasher = CountingHasher(time_cost=1, memory_cost=1024, parallelism=1)
    monkeypatch.setattr(passwords, "_HASHER", hasher)
    known_hash = env.svc.store.query_one("SELECT password_hash FROM accounts WHERE username = 'trainee'")
    client = env.client()
    assert _attempt(client, "trainee", "wrong") == 401
    assert verified == [known_hash["password_hash"]]
    assert _attempt(client, "nobody-here", "wrong") == 401
    assert len(verified) == 2 and verified[1].startswith("$argon2id$")
    # the dummy hash has the same parameters as the accounts' (the same work)
    assert verified[1].split("$")[3] == hasher.hash("x").split("$")[3]


def test_proxy_headers_count_only_from_trusted_proxies(tmp_path: Path) -> None:
    """An attacker's script against the real server: rotating X-Forwarded-For gives no fresh tries."""
    import socket
    import threading
    import time

    import httpx
    import uvicorn

    from backend.serve import uvicorn_options

    def serve(trusted: str):  # type: ignore[no-untyped-def]
        settings = settings_for(
            tmp_path / trusted.replace("/", "_").replace(".", "_"), trusted_proxies=trusted
        )
        app = create_app(settings, pump=False)
        with app.state.services.store.write() as db:
            create_account(db, username="clinician", display_name="C", role=Role.CLINICIAN,
                           password=PASSWORD, now=time.time())  # fmt: skip
        sock = socket.socket()
        sock.bind(("127.0.0.1", 0))
        config = uvicorn.Config(app, log_level="warning", **uvicorn_options(settings))
        server = uvicorn.Server(config)
        thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
        thread.start()
        while not server.started:
            time.sleep(0.01)
        return server, thread, f"http://127.0.0.1:{sock.getsockname()[1]}"

    def guesses(base_url: str) -> list[int]:
        # A guard against a hang, not a time limit (httpx's 5 s default was hit on a loaded machine).
        with httpx.Client(base_url=base_url, timeout=60) as client:
            return [
                client.post(
                    "/api/auth/login",
                    json={"username": "clinician", "password": "wrong"},
                    headers={"X-Forwarded-For": f"198.51.100.{i}"},
                ).status_code
                for i in range(8)
            ]

    for trusted, expected in (("", [401] * 3 + [429] * 5), ("127.0.0.1", [401] * 8)):
        server, thread, base_url = serve(trusted)
        try:
            assert guesses(base_url) == expected, trusted
        finally:
            server.should_exit = True
            thread.join(timeout=10)


def test_password_policy_refuses_guessable_passwords_naming_the_field(env) -> None:
    admin = env.client(Role.ADMIN)
    for weak in ("aaaaaaaaaa", " " * 10, "password123", "newclinic1", "Newclinic-2026"):
        body = {"username": "newclinic", "display_name": "New Clinic", "role": "clinician", "password": weak}
        response = admin.post("/api/accounts", json=body)
        assert response.status_code == 422, weak
        assert response.json()["detail"][0]["loc"][-1] in ("password", "body"), response.text
        assert "password" in response.json()["detail"][0]["msg"]
    assert env.svc.store.query_one("SELECT 1 FROM accounts WHERE username = 'newclinic'") is None


def test_a_one_time_password_must_be_changed_before_anything_else(env) -> None:
    admin = env.client(Role.ADMIN)
    body = {
        "username": "newclinic",
        "display_name": "New",
        "role": "clinician",
        "password": "plum-orbit-candle-7",
    }
    assert admin.post("/api/accounts", json=body).status_code == 201
    client = env.client()
    logged = env.login(client, "newclinic", "plum-orbit-candle-7")
    assert logged["user"]["must_change_password"] is True
    refused = client.get("/api/patients")
    assert refused.status_code == 403 and "password change required" in refused.json()["detail"]
    assert client.get("/api/auth/me").status_code == 200
    assert client.post("/api/device/estop", json={}).status_code == 200  # the stop is never refused
    change = {"current_password": "plum-orbit-candle-7", "new_password": "aaaaaaaaaa"}
    weak = client.post("/api/auth/password", json=change)
    assert weak.status_code == 422 and weak.json()["detail"][0]["loc"] == ["body", "new_password"]
    wrong = client.post("/api/auth/password", json={**change, "current_password": "not-it-at-all"})
    assert wrong.status_code == 401
    same = client.post("/api/auth/password", json={**change, "new_password": change["current_password"]})
    assert same.status_code == 422
    ok = client.post("/api/auth/password", json={**change, "new_password": "violet-harbour-lantern-42"})
    assert ok.status_code == 200 and ok.json()["user"]["must_change_password"] is False
    assert client.get("/api/patients").status_code == 200
    # an admin resetting it makes it one-time again
    account_id = logged["user"]["id"]
    assert (
        admin.patch(f"/api/accounts/{account_id}", json={"password": "quartz-meadow-pillar-3"}).status_code
        == 200
    )
    again = env.client()
    assert env.login(again, "newclinic", "quartz-meadow-pillar-3")["user"]["must_change_password"] is True


def test_demo_passwords_are_one_time(env) -> None:
    from backend.demo_accounts import create_demo_accounts, require_password_change

    passwords = create_demo_accounts(env.svc.store, env.clock())
    require_password_change(env.svc.store, list(passwords))
    client = env.client()
    assert env.login(client, "demo.clinician", passwords["demo.clinician"])["user"]["must_change_password"]
    assert client.get("/api/patients").status_code == 403


def test_a_login_ends_at_its_absolute_lifetime_however_active(tmp_path: Path) -> None:
    clock = FakeClock()
    settings = settings_for(tmp_path, session_idle_timeout_s=600.0, session_max_lifetime_s=2000.0)
    app = create_app(settings, clock=clock, pump=False)
    with app.state.services.store.write() as db:
        create_account(db, username="clinician", display_name="C", role=Role.CLINICIAN,
                       password=PASSWORD, now=clock())  # fmt: skip
    client = TestClient(app)
    cookie = client.post("/api/auth/login", json={"username": "clinician", "password": PASSWORD})
    assert "Max-Age=2000" in cookie.headers["set-cookie"]
    for _ in range(4):  # active every 500 s: never idle
        clock.advance(500.0)
        assert client.get("/api/auth/me").status_code == 200
    clock.advance(1.0)
    expired = client.get("/api/auth/me")
    assert expired.status_code == 401 and "after sign-in" in expired.json()["detail"]
    app.state.services.store.close()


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
