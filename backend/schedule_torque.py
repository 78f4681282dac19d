"""Whether a patient's torque limit can hold a stiffness schedule, judged when it is chosen.

The impedance law asks for tau_d = k_v (theta_d - theta) (CEP 2015 eq. 17). A walking knee can be
anywhere in its range of walking while the schedule is in any phase (a patient slower or faster
than the reference, a step cut short), so the torque a phase may ask for is its stiffness times
the largest distance from its reference angle (the normal-gait trajectory, or its equilibrium) to
either end of that range. Above the patient's torque limit the supervisor clips the assistance and
the measured torque is driven towards the trip: the schedule is flagged before the session starts.
"""

from __future__ import annotations

import math

from fastapi import APIRouter
from pydantic import BaseModel

from backend.context import CareUser, RowId, Svc, visible_patient
from backend.schedules import Phase, Reference, load_version
from controller.control.gait_reference import GaitReference

router = APIRouter(tags=["schedules"])

_SAMPLES = 1000  # per gait cycle: 0.1 % steps


class TorqueCheckOut(BaseModel):
    """The torque a schedule may ask of the patient's knee, against the patient's limit."""

    expected_peak_nm: float
    #: The phase (1-based) that asks for it, its stiffness and the angle it acts over.
    phase_number: int
    stiffness_nm_per_rad: float
    deviation_deg: float
    torque_limit_nm: float
    holds: bool


def expected_peak(phases: list[Phase], reference: GaitReference | None = None) -> tuple[float, int, float]:
    """(peak torque N m, 1-based phase, deviation rad) over the schedule's phases."""
    ref = reference or GaitReference()
    angles = [ref.angle_rad(i / _SAMPLES) for i in range(_SAMPLES)]
    low, high = min(angles), max(angles)
    best = (0.0, 1, 0.0)
    for number, phase in enumerate(phases, start=1):
        if phase.reference is Reference.EQUILIBRIUM and phase.equilibrium_angle_deg is not None:
            targets = [math.radians(phase.equilibrium_angle_deg)]
        else:
            first = math.floor(phase.start_percent / 100 * _SAMPLES)
            last = max(first + 1, math.ceil(phase.end_percent / 100 * _SAMPLES))
            targets = angles[first:last]
        deviation = max(max(t - low, high - t) for t in targets)
        torque = phase.stiffness_nm_per_rad * deviation
        if torque > best[0]:
            best = (torque, number, deviation)
    return best


@router.get("/api/schedule-versions/{version_id}/torque-check")
def torque_check(version_id: RowId, user: CareUser, svc: Svc) -> TorqueCheckOut:
    version = load_version(svc, user, version_id)
    patient = visible_patient(svc, user, version.patient_id, include_deleted=True)
    peak, number, deviation = expected_peak(version.phases)
    limit = float(patient["torque_limit_nm"])
    return TorqueCheckOut(
        expected_peak_nm=peak,
        phase_number=number,
        stiffness_nm_per_rad=version.phases[number - 1].stiffness_nm_per_rad,
        deviation_deg=math.degrees(deviation),
        torque_limit_nm=limit,
        holds=peak <= limit,
    )
