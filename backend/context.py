"""What every request handler needs: the store, settings, clock, device link, and who is asking.

Roles are checked here for every endpoint (`require_roles`) and, through `visible_patient`, for every
patient-scoped record: a trainee sees demo patients only.
"""

from __future__ import annotations

import hashlib
import hmac
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING, Annotated, Any
from urllib.parse import urlsplit

import sqlite_utils
from fastapi import Depends, HTTPException, Path, Query, Request, WebSocket

from backend import audit_chain
from backend.db import Store
from backend.settings import BackendSettings
from backend.throttle import LoginThrottle

if TYPE_CHECKING:
    from backend.audit_anchor import AuditAnchor
    from backend.compaction import Compactor
    from backend.device_link import DeviceLink
    from backend.recorder import Recorder
    from backend.telemetry_hub import TelemetryHub

SESSION_COOKIE = "genu_session"
CSRF_HEADER = "X-Genu-CSRF"
_SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
#: What an account with a one-time password may do before it chose its own (stopping the device is
#: never refused to a signed-in user).
PASSWORD_CHANGE_PATHS = frozenset(
    {"/api/auth/me", "/api/auth/password", "/api/auth/logout", "/api/device/estop"}
)
#: Refresh a login's last-seen time at most this often (saves a write per request).
_TOUCH_INTERVAL_S = 5.0

Clock = Callable[[], float]


class Role(StrEnum):
    ADMIN = "admin"  # accounts and audit
    CLINICIAN = "clinician"  # patients, schedules, real and simulated sessions
    TRAINEE = "trainee"  # simulated device and demo patients only


@dataclass(frozen=True)
class User:
    id: int
    username: str
    role: Role
    display_name: str
    csrf_token: str
    token_sha256: str
    must_change_password: bool = False

    def public(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "username": self.username,
            "role": self.role.value,
            "display_name": self.display_name,
        }


@dataclass
class Services:
    settings: BackendSettings
    store: Store
    clock: Clock
    throttle: LoginThrottle
    link: DeviceLink | None = None
    recorder: Recorder | None = None
    hub: TelemetryHub | None = None
    compactor: Compactor | None = None
    anchor: AuditAnchor | None = None
    extras: dict[str, Any] = field(default_factory=dict)

    def audit(
        self,
        db: sqlite_utils.Database,
        user: User | None,
        action: str,
        target_type: str,
        target_id: int | None,
        detail: dict[str, Any] | None = None,
    ) -> None:
        audit_chain.append(
            db,
            at_unix_s=self.clock(),
            account_id=user.id if user else None,
            action=action,
            target_type=target_type,
            target_id=target_id,
            detail=detail,
        )

    def audit_now(self, user: User | None, action: str, target_type: str, target_id: int | None) -> None:
        """Append one audit record and return once it is durable (shares a commit with concurrent ones)."""
        at_unix_s = self.clock()  # when the request asked, not when the group commit ran
        self.store.write_grouped(
            lambda db: audit_chain.append(
                db,
                at_unix_s=at_unix_s,
                account_id=user.id if user else None,
                action=action,
                target_type=target_type,
                target_id=target_id,
            )
        )


def services(request: Request) -> Services:
    svc: Services = request.app.state.services
    return svc


def token_sha256(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def check_origin(headers: Any, host: str | None) -> None:
    """Refuse a request whose Origin (or Referer) names another site than the one it reached."""
    source = headers.get("origin") or headers.get("referer")
    if not source:
        return
    if source == "null" or not host or urlsplit(source).netloc.lower() != host.lower():
        raise HTTPException(status_code=403, detail=f"cross-origin request refused (origin {source!r})")


def _user_from_token(svc: Services, token: str | None) -> User:
    if not token:
        raise HTTPException(status_code=401, detail="not logged in")
    digest = token_sha256(token)
    row = svc.store.query_one(
        "SELECT a.id, a.username, a.role, a.display_name, a.active, a.must_change_password,"
        " s.csrf_token, s.created_at_unix_s, s.last_seen_unix_s"
        " FROM auth_sessions s JOIN accounts a ON a.id = s.account_id WHERE s.token_sha256 = ?",
        (digest,),
    )
    if row is None or not row["active"]:
        raise HTTPException(status_code=401, detail="not logged in")
    now = svc.clock()
    idle_s = now - row["last_seen_unix_s"]
    expired = ""
    if idle_s > svc.settings.session_idle_timeout_s:
        expired = f"session expired after {svc.settings.session_idle_timeout_s:g} s idle"
    elif now - row["created_at_unix_s"] > svc.settings.session_max_lifetime_s:
        expired = f"session expired {svc.settings.session_max_lifetime_s:g} s after sign-in; sign in again"
    if expired:
        with svc.store.write() as db:
            db.execute("DELETE FROM auth_sessions WHERE token_sha256 = ?", [digest])
        raise HTTPException(status_code=401, detail=expired)
    if idle_s > _TOUCH_INTERVAL_S:
        svc.store.write_grouped(
            lambda db: db.execute(
                "UPDATE auth_sessions SET last_seen_unix_s = ? WHERE token_sha256 = ?", [now, digest]
            )
        )
    return User(
        row["id"],
        row["username"],
        Role(row["role"]),
        row["display_name"],
        row["csrf_token"],
        digest,
        bool(row["must_change_password"]),
    )


def _refuse_until_password_changed(user: User, path: str) -> None:
    if user.must_change_password and path not in PASSWORD_CHANGE_PATHS:
        raise HTTPException(
            status_code=403,
            detail="password change required: replace this one-time password first (POST /api/auth/password)",
        )


def current_user(request: Request) -> User:
    """The logged-in account; state-changing requests must also pass the CSRF checks."""
    svc = services(request)
    user = _user_from_token(svc, request.cookies.get(SESSION_COOKIE))
    _refuse_until_password_changed(user, request.url.path)
    if request.method not in _SAFE_METHODS:
        check_origin(request.headers, request.headers.get("host"))
        sent = request.headers.get(CSRF_HEADER, "")
        if not hmac.compare_digest(sent.encode(), user.csrf_token.encode()):
            raise HTTPException(status_code=403, detail=f"missing or wrong {CSRF_HEADER} header")
    return user


def websocket_user(websocket: WebSocket) -> User:
    """Cookie login for the live channel; the Origin must be this site (no CSRF header on WebSockets)."""
    svc: Services = websocket.app.state.services
    check_origin(websocket.headers, websocket.headers.get("host"))
    user = _user_from_token(svc, websocket.cookies.get(SESSION_COOKIE))
    _refuse_until_password_changed(user, websocket.url.path)
    return user


def require_roles(*roles: Role) -> Callable[[Request], User]:
    allowed = frozenset(roles)
    needs = " or ".join(r.value for r in roles)

    def dependency(request: Request) -> User:
        user = current_user(request)
        if user.role not in allowed:
            raise HTTPException(
                status_code=403,
                detail=f"role {user.role.value!r} may not do this (needs {needs})",
            )
        return user

    return dependency


CARE_ROLES = (Role.CLINICIAN, Role.TRAINEE)


def visible_patient(
    svc: Services, user: User, patient_id: int, *, include_deleted: bool = False
) -> dict[str, Any]:
    """The patient row if this user may see it; 404 otherwise (existence is not revealed)."""
    row = svc.store.query_one("SELECT * FROM patients WHERE id = ?", (patient_id,))
    if (
        row is None
        or (row["deleted"] and not include_deleted)
        or (user.role is Role.TRAINEE and not row["is_demo"])
        or user.role is Role.ADMIN
    ):
        raise HTTPException(status_code=404, detail=f"patient {patient_id} not found")
    return row


def now_clock() -> float:
    return time.time()


Svc = Annotated[Services, Depends(services)]
AnyUser = Annotated[User, Depends(current_user)]
CareUser = Annotated[User, Depends(require_roles(*CARE_ROLES))]
AdminUser = Annotated[User, Depends(require_roles(Role.ADMIN))]

#: SQLite integers are signed 64-bit: ids and sequence numbers beyond are refused as bad input.
INT64_MAX = 2**63 - 1
RowId = Annotated[int, Path(ge=1, le=INT64_MAX)]
SeqNo = Annotated[int | None, Query(ge=0, le=INT64_MAX)]
