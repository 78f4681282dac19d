"""Password hashing (Argon2id, argon2-cffi defaults: RFC 9106 low-memory profile) and the policy.

The policy is zxcvbn's estimate (Dropbox's password strength model: dictionaries, names, keyboard
patterns, repeats, dates), at least score 3 ("safely unguessable: moderate protection from offline
slow-hash scenario"), and at least 10 characters.
"""

from __future__ import annotations

from collections.abc import Sequence

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError
from zxcvbn import zxcvbn

_HASHER = PasswordHasher()

#: Shortest password an account may have.
MIN_PASSWORD_LENGTH = 10
#: Lowest zxcvbn score (0..4) a password may have.
MIN_ZXCVBN_SCORE = 3
#: zxcvbn's run time grows with the length; beyond this the rest adds nothing to its estimate.
_ZXCVBN_PREFIX = 100

_dummy: tuple[PasswordHasher, str] | None = None


def hash_password(password: str) -> str:
    return _HASHER.hash(password)


def verify_password(password_hash: str, password: str) -> bool:
    try:
        return _HASHER.verify(password_hash, password)
    except (VerificationError, InvalidHashError):
        return False


def verify_against_dummy(password: str) -> bool:
    """Verify against a hash of nothing, made with the current parameters: a login for an unknown
    or inactive account costs the same Argon2 work as one for a known account. Always False."""
    global _dummy
    if _dummy is None or _dummy[0] is not _HASHER:
        _dummy = (_HASHER, _HASHER.hash("genu-unknown-account"))
    verify_password(_dummy[1], password)
    return False


def check_password_policy(password: str, user_inputs: Sequence[str] = ()) -> None:
    """Raise ValueError naming the rule a password breaks (the account's own names count against it)."""
    if len(password) < MIN_PASSWORD_LENGTH:
        raise ValueError(f"password must have at least {MIN_PASSWORD_LENGTH} characters")
    if not password.strip():
        raise ValueError("password must not be only spaces")
    verdict = zxcvbn(password[:_ZXCVBN_PREFIX], user_inputs=[u for u in user_inputs if u])
    if verdict["score"] < MIN_ZXCVBN_SCORE:
        feedback = verdict["feedback"]
        hints = " ".join(filter(None, [feedback.get("warning", ""), *feedback.get("suggestions", [])]))
        raise ValueError(
            f"password too easy to guess (strength {verdict['score']} of 4, needs {MIN_ZXCVBN_SCORE})"
            + (f": {hints}" if hints else "")
        )
