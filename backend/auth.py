"""Login, logout, password change and who-am-I. Server-side sessions in an HttpOnly, SameSite=Strict
cookie (Secure under TLS), ending after `session_idle_timeout_s` idle or `session_max_lifetime_s`."""

from __future__ import annotations

import math
import secrets

from fastapi import APIRouter, HTTPException, Request, Response
from pydantic import BaseModel, Field

from backend.context import (
    SESSION_COOKIE,
    AnyUser,
    Role,
    Services,
    Svc,
    User,
    check_origin,
    token_sha256,
)
from backend.passwords import (
    check_password_policy,
    hash_password,
    verify_against_dummy,
    verify_password,
)
from backend.replies import OkOut

router = APIRouter(prefix="/api/auth", tags=["auth"])


class LoginRequest(BaseModel):
    username: str = Field(min_length=1, max_length=64)
    password: str = Field(min_length=1, max_length=256)


class PasswordChange(BaseModel):
    current_password: str = Field(min_length=1, max_length=256)
    new_password: str = Field(min_length=1, max_length=256)


class UserOut(BaseModel):
    id: int
    username: str
    role: Role
    display_name: str
    #: The password was set by someone else (one-time): only a password change is allowed until then.
    must_change_password: bool


class LoginOut(BaseModel):
    user: UserOut
    csrf_token: str


def _user_out(user: User) -> UserOut:
    return UserOut(
        id=user.id,
        username=user.username,
        role=user.role,
        display_name=user.display_name,
        must_change_password=user.must_change_password,
    )


def client_address(request: Request) -> str:
    """The socket's peer, or a trusted proxy's X-Forwarded-For as uvicorn applied it (backend/serve.py)."""
    return request.client.host if request.client else "unknown"


def _refuse_while_throttled(svc: Services, keys: tuple[str, ...]) -> None:
    wait_s = svc.throttle.retry_after_s(*keys)
    if wait_s > 0:
        raise HTTPException(
            status_code=429,
            detail=f"too many failed logins; retry in {math.ceil(wait_s)} s",
            headers={"Retry-After": str(math.ceil(wait_s))},
        )


@router.post("/login")
def login(body: LoginRequest, request: Request, response: Response, svc: Svc) -> LoginOut:
    check_origin(request.headers, request.headers.get("host"))
    keys = svc.throttle.keys(body.username, client_address(request))
    _refuse_while_throttled(svc, keys)
    row = svc.store.query_one("SELECT * FROM accounts WHERE username = ?", (body.username,))
    if row is None or not row["active"]:
        valid = verify_against_dummy(body.password)  # the same Argon2 work as for a known account
    else:
        valid = verify_password(row["password_hash"], body.password)
    if row is None or not valid:
        svc.throttle.failed(*keys)
        with svc.store.write() as db:
            svc.audit(db, None, "login.failed", "account", row["id"] if row else None)
        raise HTTPException(status_code=401, detail="wrong username or password")
    svc.throttle.succeeded(keys[0])
    token = secrets.token_urlsafe(32)
    csrf = secrets.token_urlsafe(32)
    now = svc.clock()
    with svc.store.write() as db:
        db.execute(
            "INSERT INTO auth_sessions (token_sha256, account_id, csrf_token, created_at_unix_s,"
            " last_seen_unix_s) VALUES (?, ?, ?, ?, ?)",
            [token_sha256(token), row["id"], csrf, now, now],
        )
        svc.audit(db, None, "login", "account", row["id"])
    response.set_cookie(
        SESSION_COOKIE,
        token,
        httponly=True,
        samesite="strict",
        secure=svc.settings.cookie_secure or svc.settings.tls_enabled,
        path="/",
        max_age=int(svc.settings.session_max_lifetime_s),
    )
    user = User(
        row["id"],
        row["username"],
        Role(row["role"]),
        row["display_name"],
        csrf,
        token_sha256(token),
        bool(row["must_change_password"]),
    )
    return LoginOut(user=_user_out(user), csrf_token=csrf)


@router.post("/password")
def change_password(body: PasswordChange, request: Request, user: AnyUser, svc: Svc) -> LoginOut:
    """Replace one's own password (a one-time password must be replaced before anything else)."""
    keys = svc.throttle.keys(user.username, client_address(request))
    _refuse_while_throttled(svc, keys)
    row = svc.store.query_one("SELECT * FROM accounts WHERE id = ?", (user.id,))
    if row is None or not verify_password(row["password_hash"], body.current_password):
        svc.throttle.failed(*keys)
        raise HTTPException(status_code=401, detail="current_password is wrong")
    if body.new_password == body.current_password:
        raise _policy_error("new_password must differ from current_password")
    try:
        check_password_policy(body.new_password, (row["username"], row["display_name"], "genu"))
    except ValueError as exc:
        raise _policy_error(str(exc)) from exc
    with svc.store.write() as db:
        db.execute(
            "UPDATE accounts SET password_hash = ?, must_change_password = 0 WHERE id = ?",
            [hash_password(body.new_password), user.id],
        )
        # Every other login of this account ends; this one goes on.
        db.execute(
            "DELETE FROM auth_sessions WHERE account_id = ? AND token_sha256 != ?",
            [user.id, user.token_sha256],
        )
        svc.audit(db, user, "account.password_changed", "account", user.id)
    changed = User(user.id, user.username, user.role, user.display_name, user.csrf_token, user.token_sha256)
    return LoginOut(user=_user_out(changed), csrf_token=user.csrf_token)


def _policy_error(message: str) -> HTTPException:
    return HTTPException(
        status_code=422,
        detail=[{"loc": ["body", "new_password"], "msg": message, "type": "password_policy"}],
    )


@router.post("/logout")
def logout(response: Response, user: AnyUser, svc: Svc) -> OkOut:
    with svc.store.write() as db:
        db.execute("DELETE FROM auth_sessions WHERE token_sha256 = ?", [user.token_sha256])
        svc.audit(db, user, "logout", "account", user.id)
    response.delete_cookie(SESSION_COOKIE, path="/")
    return OkOut(ok=True)


@router.get("/me")
def me(user: AnyUser) -> LoginOut:
    return LoginOut(user=_user_out(user), csrf_token=user.csrf_token)
