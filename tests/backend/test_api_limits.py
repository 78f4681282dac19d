"""GET /api/limits: the patient form's maxima from the controller's configured limits, and a patient
whose limits the controller would refuse at session start is refused when saved, at the field."""

from __future__ import annotations

import math

from backend.context import Role
from controller.settings import ControllerSettings
from tests.backend.conftest import Env

CONFIGURED = {"torque_limit_nm": 7.5, "knee_min_rad": 0.0, "knee_max_rad": math.radians(80.0)}


def test_limits_come_from_the_controller_and_bound_the_patient(env: Env) -> None:
    env.controller.status["configured_limits"] = dict(CONFIGURED)
    client = env.client(Role.CLINICIAN)
    limits = client.get("/api/limits").json()
    assert limits == {
        "torque_limit_max_nm": 7.5,
        "knee_min_deg": 0.0,
        "knee_max_deg": 80.0,
        "source": "controller",
    }

    refused = client.post("/api/patients", json=env.patient_body(torque_limit_nm=10.0, knee_max_deg=85.0))
    assert refused.status_code == 422
    by_field = {e["loc"][-1]: e["msg"] for e in refused.json()["detail"]}
    assert "7.5 N·m" in by_field["torque_limit_nm"] and "80°" in by_field["knee_max_deg"]

    patient = env.create_patient(client, torque_limit_nm=7.5, knee_max_deg=80.0)
    patched = client.patch(f"/api/patients/{patient['id']}", json={"torque_limit_nm": 9.0})
    assert patched.status_code == 422 and patched.json()["detail"][0]["loc"] == ["body", "torque_limit_nm"]
    assert client.get(f"/api/patients/{patient['id']}").json()["torque_limit_nm"] == 7.5  # unchanged


def test_without_the_controller_the_configuration_defaults_stand_in(env: Env) -> None:
    env.controller.status.pop("configured_limits", None)
    limits = env.client(Role.TRAINEE).get("/api/limits").json()
    assert limits["source"] == "defaults"
    assert limits["torque_limit_max_nm"] == ControllerSettings.model_fields["torque_limit_nm"].default
