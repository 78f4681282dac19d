"""The assist endpoints of a live session: ASSIST reaches the controller with the therapist's
bounds as pairs, within the session; bad bounds are refused by field; each adaptation the
controller reports is added to the session's events once."""

from __future__ import annotations

from typing import Any

from backend.context import Role
from controller.link.messages import CommandKind
from tests.backend.conftest import Env
from tests.backend.test_api_live_controls import _running, _sent

CHANGE = {"cycle": 3, "phase": 1, "t_s": 9.1, "from_nm_per_rad": 40.0, "to_nm_per_rad": 36.0,
          "rms_error_rad": 0.01, "assisted_error_rad": 0.004, "mean_effort_nm": 1.9}  # fmt: skip


def test_start_freeze_and_changes_recorded_once(env: Env) -> None:
    client, sid, _phases = _running(env)
    bounds = [
        {"min_nm_per_rad": 10.0, "max_nm_per_rad": 120.0},
        {"min_nm_per_rad": 10.0, "max_nm_per_rad": 80.0},
    ]
    started = client.post(f"/api/sessions/{sid}/assist", json={"action": "start", "bounds": bounds})
    assert started.status_code == 200, started.text
    assert _sent(env, CommandKind.ASSIST)[-1] == {"action": "start", "bounds": [[10.0, 120.0], [10.0, 80.0]]}
    assert client.post(f"/api/sessions/{sid}/assist", json={"action": "freeze"}).status_code == 200

    status: dict[str, Any] = {
        "active": True, "frozen": False, "cycle": 4, "stiffness_nm_per_rad": [100.0, 36.0],
        "bounds": [[10.0, 120.0], [10.0, 80.0]], "changes": 1, "recent_changes": [CHANGE],
    }  # fmt: skip
    env.controller.status["assist"] = status
    for _ in range(2):
        shown = client.get(f"/api/sessions/{sid}/assist").json()
        assert shown["stiffness_nm_per_rad"] == [100.0, 36.0]
    events = env.svc.store.query_all(
        "SELECT detail_json FROM session_events WHERE session_id = ? AND kind = 'schedule_change'", (sid,)
    )
    assert len([e for e in events if '"assist": 1' in e["detail_json"]]) == 1


def test_bad_bounds_and_outside_a_live_session_are_refused(env: Env) -> None:
    client, sid, _phases = _running(env)
    bad = client.post(
        f"/api/sessions/{sid}/assist",
        json={"action": "start", "bounds": [{"min_nm_per_rad": -1.0, "max_nm_per_rad": 80.0}]},
    )
    assert bad.status_code == 422 and "min_nm_per_rad" in bad.text
    assert client.post(f"/api/sessions/{sid}/assist", json={"action": "jump"}).status_code == 422
    assert client.post(f"/api/sessions/{sid}/stop").status_code == 200
    late = client.post(f"/api/sessions/{sid}/assist", json={"action": "freeze"})
    assert late.status_code == 409
    assert (
        env.client(Role.ADMIN).post(f"/api/sessions/{sid}/assist", json={"action": "freeze"}).status_code
        == 403
    )


def test_the_status_says_whether_the_patients_pace_is_found_and_the_cycles_left_unadapted(env: Env) -> None:
    client, sid, _phases = _running(env)
    env.controller.status["assist"] = {"active": True, "cycle": 6, "unsteady_cycles": 2}
    env.controller.status.update(gait_timing="trajectory", pace_locked=False)
    shown = client.get(f"/api/sessions/{sid}/assist").json()
    assert (shown["follows_pace"], shown["pace_locked"], shown["unsteady_cycles"]) == (False, False, 2)
    env.controller.status.update(gait_timing="online", pace_locked=False)
    shown = client.get(f"/api/sessions/{sid}/assist").json()
    assert (shown["follows_pace"], shown["pace_locked"]) == (True, False)
    env.controller.status.update(pace_locked=True)
    assert client.get(f"/api/sessions/{sid}/assist").json()["pace_locked"] is True
