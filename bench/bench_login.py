"""A failed sign-in for a known and for an unknown account: the same Argon2 work for both, so the
answer's time does not tell which user names exist. In process, the real Argon2id parameters, a
fresh client address per try (the throttle's delays are not what is measured)."""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

#: Before the dummy hash (measured against `./scripts/demo`): a known user's failed sign-in took
#: 514 ms, an unknown user's 112 ms.
BEFORE_KNOWN_MS = 514.0
BEFORE_UNKNOWN_MS = 112.0


def run(seconds: float, **_: Any) -> list[dict[str, Any]]:
    from fastapi.testclient import TestClient

    from backend.accounts import create_account
    from backend.app import create_app
    from backend.context import Role
    from backend.settings import BackendSettings

    with tempfile.TemporaryDirectory() as folder:
        settings = BackendSettings(db_path=Path(folder) / "g.sqlite", frontend_dist=Path(folder) / "none")
        app = create_app(settings, pump=False)
        with app.state.services.store.write() as db:
            create_account(db, username="clinician", display_name="C", role=Role.CLINICIAN,
                           password="violet-harbour-lantern-42", now=time.time())  # fmt: skip
        times: dict[str, list[float]] = {"clinician": [], "nobody.here": []}
        deadline = time.monotonic() + seconds
        n = 0
        while time.monotonic() < deadline or n < 2:  # at least one try of each
            for username, taken in times.items():
                n += 1
                client = TestClient(app, client=(f"10.{n // 65536 % 256}.{n // 256 % 256}.{n % 256}", 5000))
                start = time.perf_counter()
                code = client.post("/api/auth/login", json={"username": username, "password": "wrong-guess"})
                taken.append((time.perf_counter() - start) * 1000.0)
                assert code.status_code == 401, code.text
        app.state.services.store.close()
    known = statistics.median(times["clinician"])
    unknown = statistics.median(times["nobody.here"])
    condition = f"{len(times['clinician'])} tries each, Argon2id defaults, in process"
    return [
        {"bench": "login", "figure": "failed sign-in, known account, p50", "value": known, "unit": "ms",
         "condition": condition, "anchor": "before the dummy hash", "anchor_value": BEFORE_KNOWN_MS},
        {"bench": "login", "figure": "failed sign-in, unknown account, p50", "value": unknown, "unit": "ms",
         "condition": condition, "anchor": "before the dummy hash", "anchor_value": BEFORE_UNKNOWN_MS},
        {"bench": "login", "figure": "unknown / known time", "value": unknown / known, "unit": "1",
         "condition": condition, "anchor": "the same work for both", "anchor_value": 1.0},
    ]  # fmt: skip
