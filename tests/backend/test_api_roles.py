"""Role x endpoint matrix: every endpoint refuses roles that may not use it, and anonymous callers."""

from __future__ import annotations

from typing import Any

import pytest

from backend.context import Role

ADMIN = {Role.ADMIN}
CARE = {Role.CLINICIAN, Role.TRAINEE}
EVERYONE = set(Role)


def resources(env) -> dict[str, Any]:
    clinician = env.client(Role.CLINICIAN)
    demo = env.create_patient(clinician, is_demo=True)
    schedule = clinician.post(
        f"/api/patients/{demo['id']}/schedules", json={"name": "s", "phases": env.phases()}
    ).json()
    session = clinician.post(
        "/api/sessions",
        json={
            "patient_id": demo["id"],
            "schedule_version_id": schedule["latest"]["id"],
            "mode": "variable_impedance",
            "device": "simulated",
        },
    ).json()
    account = clinician.get("/api/auth/me").json()["user"]["id"]
    return {
        "p": demo["id"],
        "s": schedule["id"],
        "v": schedule["latest"]["id"],
        "x": session["id"],
        "a": account,
    }


def endpoints(env, r: dict[str, Any]) -> list[tuple[str, str, Any, set[Role]]]:
    p, s, v, x, a = r["p"], r["s"], r["v"], r["x"], r["a"]
    return [
        ("GET", "/api/auth/me", None, EVERYONE),
        ("GET", "/api/accounts", None, ADMIN),
        (
            "POST",
            "/api/accounts",
            {"username": "new.one", "display_name": "N", "role": "trainee", "password": "long enough pw"},
            ADMIN,
        ),
        ("PATCH", f"/api/accounts/{a}", {"display_name": "Renamed"}, ADMIN),
        ("GET", "/api/audit", None, ADMIN),
        ("GET", "/api/audit/verify", None, ADMIN),
        ("GET", "/api/patients", None, CARE),
        ("POST", "/api/patients", env.patient_body(is_demo=True), CARE),
        ("GET", f"/api/patients/{p}", None, CARE),
        ("PATCH", f"/api/patients/{p}", {"notes": "n"}, CARE),
        ("GET", "/api/schedule-templates", None, CARE),
        ("GET", f"/api/patients/{p}/schedules", None, CARE),
        ("POST", f"/api/patients/{p}/schedules", {"name": "t", "phases": env.phases()}, CARE),
        ("GET", f"/api/schedules/{s}", None, CARE),
        ("POST", f"/api/schedules/{s}/versions", {"phases": env.phases()}, CARE),
        ("GET", f"/api/schedule-versions/{v}", None, CARE),
        ("POST", "/api/sessions", {"patient_id": p, "mode": "transparent", "device": "simulated"}, CARE),
        ("GET", f"/api/sessions/{x}", None, CARE),
        ("GET", f"/api/patients/{p}/sessions", None, CARE),
        ("POST", f"/api/sessions/{x}/start", None, CARE),
        (
            "POST",
            f"/api/sessions/{x}/impedance",
            {"stiffness_nm_per_rad": 30, "damping_nm_s_per_rad": 1},
            CARE,
        ),
        ("POST", f"/api/sessions/{x}/pause", None, CARE),
        ("POST", f"/api/sessions/{x}/events", {"text": "note"}, CARE),
        ("GET", f"/api/sessions/{x}/events", None, CARE),
        ("POST", f"/api/sessions/{x}/stop", None, CARE),
        ("GET", f"/api/sessions/{x}/metrics", None, CARE),
        ("GET", f"/api/sessions/{x}/samples", None, CARE),
        ("POST", f"/api/sessions/{x}/replay", None, CARE),
        ("POST", f"/api/sessions/{x}/replay/seek", {"t_s": 0.0}, CARE),
        ("GET", f"/api/patients/{p}/progress", None, CARE),
        ("GET", f"/api/sessions/{x}/export/json", None, CARE),
        ("GET", f"/api/sessions/{x}/export/csv", None, CARE),
        ("POST", f"/api/sessions/{x}/estop", {"reason": "test"}, CARE),
        ("GET", "/api/device/status", None, EVERYONE),
        ("POST", "/api/device/connect", {"device": "simulated"}, CARE),
        ("POST", "/api/device/enable", None, CARE),
        ("POST", "/api/device/disable", None, CARE),
        ("POST", "/api/device/reset-fault", None, CARE),
        ("POST", "/api/device/calibrate", {"procedure": "backlash"}, CARE),
        ("GET", "/api/device/calibration", None, CARE),
        ("POST", "/api/characterization/tests", {"test": "torque_bandwidth"}, CARE),
        ("GET", "/api/characterization/status", None, CARE),
        ("POST", "/api/characterization/confirm", None, CARE),
        ("GET", "/api/characterization/results/torque_bandwidth", None, CARE),
        ("POST", "/api/device/estop", {"reason": "test"}, EVERYONE),
        ("GET", "/api/sim/behaviours", None, CARE),
        ("POST", "/api/sim/behaviour", {"behaviour": "walker", "params": {}}, CARE),
        ("POST", "/api/sim/faults", {"fault": "bus_silence", "active": True}, CARE),
        ("GET", "/api/sim/faults", None, CARE),
        ("GET", "/api/sim/status", None, CARE),
        ("DELETE", f"/api/patients/{p}", None, CARE),
        ("POST", "/api/auth/logout", None, EVERYONE),
    ]


def test_every_api_route_is_in_the_matrix(env) -> None:
    listed = {(m, _shape(path)) for m, path, _, _ in endpoints(env, {k: 1 for k in "psvxa"})}
    routes = {
        (method, _shape(route.path))
        for route in env.app.routes
        for method in getattr(route, "methods", set()) or set()
        if route.path.startswith("/api/") and method != "HEAD"
    }
    routes -= {("POST", "/api/auth/login"), ("GET", "/api/health"), ("GET", "/api/viser")}
    assert routes - listed == set()


def _shape(path: str) -> str:
    return "/".join("{}" if part.isdigit() or part.startswith("{") else part for part in path.split("/"))


@pytest.mark.parametrize("role", list(Role))
def test_role_matrix(env, role: Role) -> None:
    r = resources(env)
    client = env.client(role)
    wrong = []
    for method, path, body, allowed in endpoints(env, r):
        response = client.request(method, path, json=body)
        refused = response.status_code in (401, 403) and "trainees may only" not in response.text
        if (role in allowed) == refused:
            wrong.append(f"{method} {path}: {response.status_code} {response.text[:120]}")
    assert wrong == []


def test_anonymous_callers_get_401_everywhere(env) -> None:
    r = resources(env)
    anonymous = env.client()
    for method, path, body, _ in endpoints(env, r):
        assert anonymous.request(method, path, json=body).status_code == 401, (method, path)


def test_cross_patient_and_cross_role_records(env) -> None:
    clinician = env.client(Role.CLINICIAN)
    trainee = env.client(Role.TRAINEE)
    real = env.create_patient(clinician)
    other = env.create_patient(clinician)
    real_version = clinician.post(
        f"/api/patients/{real['id']}/schedules", json={"name": "s", "phases": env.phases()}
    ).json()["latest"]["id"]
    # A session may not use another patient's schedule version.
    crossed = clinician.post(
        "/api/sessions",
        json={
            "patient_id": other["id"],
            "schedule_version_id": real_version,
            "mode": "variable_impedance",
            "device": "simulated",
        },
    )
    assert crossed.status_code == 422 and "another patient" in crossed.text
    real_session = clinician.post(
        "/api/sessions",
        json={
            "patient_id": real["id"],
            "mode": "transparent",
            "device": "real",
            "device_serial": "EPOS-1234",
        },
    )
    assert real_session.status_code == 201
    sid = real_session.json()["id"]
    for path in (
        f"/api/sessions/{sid}",
        f"/api/sessions/{sid}/events",
        f"/api/sessions/{sid}/metrics",
        f"/api/sessions/{sid}/samples",
        f"/api/sessions/{sid}/export/csv",
        f"/api/patients/{real['id']}/sessions",
        f"/api/patients/{real['id']}/progress",
    ):
        assert trainee.get(path).status_code == 404, path
    assert trainee.post(f"/api/sessions/{sid}/start").status_code == 404
    demo = env.create_patient(trainee, is_demo=True)
    assert (
        trainee.post(
            "/api/sessions",
            json={"patient_id": demo["id"], "mode": "transparent", "device": "real", "device_serial": "X"},
        ).status_code
        == 403
    )
    assert (
        trainee.post(
            "/api/sessions", json={"patient_id": real["id"], "mode": "transparent", "device": "simulated"}
        ).status_code
        == 404
    )
