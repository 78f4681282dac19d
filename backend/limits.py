"""The limits a patient's record may set, learnt from the controller's configuration.

A patient's torque limit and knee range may only narrow what the controller is configured for
(SET_LIMITS refuses anything wider, controller/safety/limits.py), so the console's patient form
takes its maxima and defaults from here, and a patient saved with more is refused at the field.
Without an answering controller the configuration's defaults stand in (controller/settings.py).
"""

from __future__ import annotations

import math
from typing import Any, Literal

from fastapi import APIRouter
from pydantic import BaseModel

from backend.context import AnyUser, Services, Svc
from controller.contract.messages import CommandKind
from controller.settings import ControllerSettings

router = APIRouter(tags=["patients"])

_DEFAULTS = {
    name: ControllerSettings.model_fields[name].default
    for name in ("torque_limit_nm", "knee_min_rad", "knee_max_rad")
}


class LimitsOut(BaseModel):
    """What a patient's safety limits may be: at most the controller's, in the form's units."""

    torque_limit_max_nm: float
    knee_min_deg: float
    knee_max_deg: float
    #: "controller": from the running controller's STATUS; "defaults": it did not answer.
    source: Literal["controller", "defaults"]


def _configured(svc: Services) -> tuple[dict[str, float], bool]:
    if svc.link is not None:
        reply = svc.link.request(CommandKind.STATUS, None, timeout_s=svc.settings.controller_timeout_s)
        configured: Any = reply.data.get("configured_limits") if reply.ok else None
        if isinstance(configured, dict) and all(
            isinstance(configured.get(k), float | int) for k in _DEFAULTS
        ):
            return {k: float(configured[k]) for k in _DEFAULTS}, True
    return dict(_DEFAULTS), False


def patient_limits(svc: Services) -> LimitsOut:
    values, from_controller = _configured(svc)
    return LimitsOut(
        torque_limit_max_nm=values["torque_limit_nm"],
        # Rounded inwards to 0.1 deg, so that a limit in degrees never lies outside the range in rad.
        knee_min_deg=math.ceil(math.degrees(values["knee_min_rad"]) * 10) / 10,
        knee_max_deg=math.floor(math.degrees(values["knee_max_rad"]) * 10) / 10,
        source="controller" if from_controller else "defaults",
    )


def limits_from_controller(svc: Services) -> LimitsOut | None:
    """The controller's limits, or None when it does not answer (then it checks at session start)."""
    limits = patient_limits(svc)
    return limits if limits.source == "controller" else None


@router.get("/api/limits")
def get_limits(user: AnyUser, svc: Svc) -> LimitsOut:
    del user
    return patient_limits(svc)
