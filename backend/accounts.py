"""Accounts (admin only). There is no default password anywhere: every account gets one explicitly."""

from __future__ import annotations

from typing import Any

import sqlite_utils
from fastapi import APIRouter, HTTPException
from pydantic import BaseModel, Field, StrictBool, model_validator

from backend.context import AdminUser, Role, RowId, Svc
from backend.passwords import MIN_PASSWORD_LENGTH, check_password_policy, hash_password
from backend.text_fields import OneLine

router = APIRouter(prefix="/api/accounts", tags=["accounts"])

USERNAME_PATTERN = r"^[A-Za-z0-9_.-]{3,64}$"


class AccountOut(BaseModel):
    id: int
    username: str
    display_name: str
    role: Role
    active: bool
    must_change_password: bool


class AccountCreate(BaseModel):
    username: str = Field(pattern=USERNAME_PATTERN)
    display_name: OneLine = Field(min_length=1, max_length=120)
    role: Role
    password: str = Field(min_length=MIN_PASSWORD_LENGTH, max_length=256)

    @model_validator(mode="after")
    def _policy(self) -> AccountCreate:
        check_password_policy(self.password, (self.username, self.display_name, "genu"))
        return self


class AccountPatch(BaseModel):
    display_name: OneLine | None = Field(default=None, min_length=1, max_length=120)
    role: Role | None = None
    active: StrictBool | None = None
    password: str | None = Field(default=None, min_length=MIN_PASSWORD_LENGTH, max_length=256)


def _out(row: dict[str, Any]) -> AccountOut:
    return AccountOut(
        id=row["id"],
        username=row["username"],
        display_name=row["display_name"],
        role=Role(row["role"]),
        active=bool(row["active"]),
        must_change_password=bool(row["must_change_password"]),
    )


def create_account(
    db: sqlite_utils.Database,
    *,
    username: str,
    display_name: str,
    role: Role,
    password: str,
    now: float,
    one_time: bool = False,
) -> int:
    """Insert an account (inside the caller's transaction); the password is hashed with Argon2id.

    `one_time`: someone else chose the password; the account must replace it at first sign-in."""
    check_password_policy(password, (username, display_name, "genu"))
    if list(db.query("SELECT 1 FROM accounts WHERE username = ?", [username])):
        raise ValueError(f"username {username!r} is taken")
    cursor = db.execute(
        "INSERT INTO accounts (username, display_name, role, password_hash, active, created_at_unix_s,"
        " must_change_password) VALUES (?, ?, ?, ?, 1, ?, ?)",
        [username, display_name, role.value, hash_password(password), now, int(one_time)],
    )
    account_id = cursor.lastrowid
    assert account_id is not None
    return int(account_id)


@router.get("")
def list_accounts(user: AdminUser, svc: Svc) -> list[AccountOut]:
    rows = svc.store.query_all("SELECT * FROM accounts ORDER BY id")
    svc.audit_now(user, "account.list", "account", None)
    return [_out(r) for r in rows]


@router.post("", status_code=201)
def create(body: AccountCreate, user: AdminUser, svc: Svc) -> AccountOut:
    with svc.store.write() as db:
        try:
            account_id = create_account(
                db,
                username=body.username,
                display_name=body.display_name,
                role=body.role,
                password=body.password,
                now=svc.clock(),
                one_time=True,
            )
        except ValueError as exc:
            raise HTTPException(status_code=409, detail=str(exc)) from exc
        svc.audit(db, user, "account.create", "account", account_id)
        row = next(iter(db.query("SELECT * FROM accounts WHERE id = ?", [account_id])))
    return _out(row)


@router.patch("/{account_id}")
def patch(account_id: RowId, body: AccountPatch, user: AdminUser, svc: Svc) -> AccountOut:
    with svc.store.write() as db:
        rows = list(db.query("SELECT * FROM accounts WHERE id = ?", [account_id]))
        if not rows:
            raise HTTPException(status_code=404, detail=f"account {account_id} not found")
        if account_id == user.id and (body.active is False or (body.role and body.role is not Role.ADMIN)):
            raise HTTPException(status_code=409, detail="an admin may not demote or deactivate themself")
        changes: dict[str, Any] = {}
        if body.display_name is not None:
            changes["display_name"] = body.display_name
        if body.role is not None:
            changes["role"] = body.role.value
        if body.active is not None:
            changes["active"] = int(body.active)
        if body.password is not None:
            try:
                check_password_policy(body.password, (rows[0]["username"], rows[0]["display_name"], "genu"))
            except ValueError as exc:
                raise HTTPException(
                    status_code=422,
                    detail=[{"loc": ["body", "password"], "msg": str(exc), "type": "password_policy"}],
                ) from exc
            changes["password_hash"] = hash_password(body.password)
            # Set by an admin for someone else: a one-time password.
            changes["must_change_password"] = int(account_id != user.id)
        if changes:
            sets = ", ".join(f"{k} = ?" for k in changes)
            db.execute(f"UPDATE accounts SET {sets} WHERE id = ?", [*changes.values(), account_id])
        if body.active is False or body.password is not None or body.role is not None:
            # A changed password, role or deactivation ends the account's open logins.
            db.execute("DELETE FROM auth_sessions WHERE account_id = ?", [account_id])
        svc.audit(db, user, "account.change", "account", account_id)
        row = next(iter(db.query("SELECT * FROM accounts WHERE id = ?", [account_id])))
    return _out(row)
