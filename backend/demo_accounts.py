"""Accounts for the demo: one per role, each with a fresh random one-time password (no default password).

The demo prints the passwords once; they are stored only as Argon2id hashes. Running it again resets
the demo accounts' passwords and returns the new ones.
"""

from __future__ import annotations

import secrets

from backend.accounts import create_account
from backend.audit_chain import append
from backend.context import Role
from backend.db import Store
from backend.passwords import hash_password

DEMO_USERS = {Role.ADMIN: "demo.admin", Role.CLINICIAN: "demo.clinician", Role.TRAINEE: "demo.trainee"}


def create_demo_accounts(store: Store, now_unix_s: float) -> dict[str, str]:
    """username -> one-time password for each demo account (created or reset)."""
    passwords: dict[str, str] = {}
    with store.write() as db:
        for role, username in DEMO_USERS.items():
            password = secrets.token_urlsafe(12)
            found = list(db.query("SELECT id FROM accounts WHERE username = ?", [username]))
            if found:
                account_id = int(found[0]["id"])
                db.execute(
                    "UPDATE accounts SET password_hash = ?, role = ?, active = 1, must_change_password = 0"
                    " WHERE id = ?",
                    [hash_password(password), role.value, account_id],
                )
                db.execute("DELETE FROM auth_sessions WHERE account_id = ?", [account_id])
            else:
                account_id = create_account(
                    db,
                    username=username,
                    display_name=f"Demo {role.value}",
                    role=role,
                    password=password,
                    now=now_unix_s,
                )
            append(
                db,
                at_unix_s=now_unix_s,
                account_id=None,
                action="account.demo_password",
                target_type="account",
                target_id=account_id,
            )
            passwords[username] = password
    return passwords


def require_password_change(store: Store, usernames: list[str]) -> None:
    """Mark these accounts' passwords one-time: each must be replaced at first sign-in."""
    with store.write() as db:
        for username in usernames:
            db.execute("UPDATE accounts SET must_change_password = 1 WHERE username = ?", [username])
