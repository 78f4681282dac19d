"""Login, logout and who-am-I. Server-side sessions in an HttpOnly, SameSite=Strict cookie."""

from __future__ import annotations

import math
import secrets

from fastapi import APIRouter, HTTPException, Request, Response
from pydantic import BaseModel, Field

from backend.context import (
    SESSION_COOKIE,
    AnyUser,
    Role,
    Svc,
    User,
    check_origin,
    token_sha256,
)
from backend.passwords import verify_password
from backend.replies import OkOut

router = APIRouter(prefix="/api/auth", tags=["auth"])


class LoginRequest(BaseModel):
    username: str = Field(min_length=1, max_length=64)
    password: str = Field(min_length=1, max_length=256)


class UserOut(BaseModel):
    id: int
    username: str
    role: Role
    display_name: str


class LoginOut(BaseModel):
    user: UserOut
    csrf_token: str


def _user_out(user: User) -> UserOut:
    return UserOut(id=user.id, username=user.username, role=user.role, display_name=user.display_name)


@router.post("/login", responses={401: {"description": "bad credentials"}, 429: {"description": "throttled"}})
def login(body: LoginRequest, request: Request, response: Response, svc: Svc) -> LoginOut:
    check_origin(request.headers, request.headers.get("host"))
    client = request.client.host if request.client else "unknown"
    keys = (f"user:{body.username.lower()}", f"addr:{client}")
    wait_s = svc.throttle.retry_after_s(*keys)
    if wait_s > 0:
        raise HTTPException(
            status_code=429,
            detail=f"too many failed logins; retry in {math.ceil(wait_s)} s",
            headers={"Retry-After": str(math.ceil(wait_s))},
        )
    row = svc.store.query_one("SELECT * FROM accounts WHERE username = ?", (body.username,))
    if row is None or not row["active"] or not verify_password(row["password_hash"], body.password):
        svc.throttle.failed(*keys)
        with svc.store.write() as db:
            svc.audit(db, None, "login.failed", "account", row["id"] if row else None)
        raise HTTPException(status_code=401, detail="wrong username or password")
    svc.throttle.succeeded(*keys)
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
        SESSION_COOKIE, token, httponly=True, samesite="strict", secure=svc.settings.cookie_secure, path="/"
    )
    user = User(row["id"], row["username"], Role(row["role"]), row["display_name"], csrf, token_sha256(token))
    return LoginOut(user=_user_out(user), csrf_token=csrf)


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
