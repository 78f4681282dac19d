"""The orthosis' hard stops keep the knee within the device range (plus the supervisor's margin)
whatever a simulated patient does, at the strongest parameters each patient model accepts.

Worst case per stop: the knee arrives at the stop at the device speed limit, the patient pushes as
hard as its model allows, and the spring adds the torque trip level in the same direction (more
and the supervisor stops the drive). The spring is left out of the plant here (broken) and its
torque added to the patient's, so the push is exactly known.
"""

from __future__ import annotations

import pytest

from controller.control.gait_reference import GaitReference
from controller.modes import PatientBehaviour
from controller.plant.leg import THIGH_SEATED_RAD, THIGH_STANDING_RAD
from controller.plant.orthosis import SimulatedOrthosis
from controller.plant.parameters import default_parameters
from controller.plant.patient import (
    CompliantParameters,
    FatiguingParameters,
    Patient,
    ResistingParameters,
    SpasticParameters,
    WalkerParameters,
    make_patient,
)
from controller.safety.limits import SafetyLimits
from controller.settings import (
    DEVICE_KNEE_MAX_RAD,
    DEVICE_KNEE_MIN_RAD,
    DEVICE_KNEE_SPEED_LIMIT_RAD_PER_S,
    ControllerSettings,
)

TRIP_NM = SafetyLimits.from_settings(ControllerSettings()).measured_torque_trip_nm
MARGIN_RAD = SafetyLimits.from_settings(ControllerSettings()).device_range_margin_rad


class _WithSpring:
    """The patient's torque plus a spring loaded to the trip level towards `sign`."""

    def __init__(self, patient: Patient, push_nm: float) -> None:
        self.patient = patient
        self.behaviour = patient.behaviour
        self.push_nm = push_nm

    @property
    def constrains_leg(self) -> bool:
        return False

    def torque_nm(self, t_s: float, knee_angle_rad: float, knee_velocity_rad_per_s: float) -> float:
        return self.patient.torque_nm(t_s, knee_angle_rad, knee_velocity_rad_per_s) + self.push_nm

    def gait_progress(self, t_s: float) -> float | None:
        return None


def _strongest(behaviour: PatientBehaviour, towards_extension: bool) -> Patient:
    """Each model at the ends of the ranges its parameters accept, pushing towards the stop."""
    end = -0.1 if towards_extension else 2.0
    resisting = ResistingParameters(
        intended_angle_rad=end, stiffness_nm_per_rad=2000.0, damping_nm_s_per_rad=0.0, max_torque_nm=200.0
    )
    table = {
        PatientBehaviour.COMPLIANT: CompliantParameters(tone_stiffness_nm_per_rad=50.0, rest_angle_rad=end),
        PatientBehaviour.RESISTING: resisting,
        PatientBehaviour.SPASTIC: SpasticParameters(
            threshold_rad_per_s=0.05,
            gain_nm_s_per_rad=500.0,
            max_torque_nm=200.0,
            rest_angle_rad=end,
            tone_stiffness_nm_per_rad=50.0,
        ),
        PatientBehaviour.WALKER: WalkerParameters(
            # The whole range at the treadmill pace: a faster gait swings the knee beyond the device
            # speed limit by itself, which the supervisor stops.
            gait=GaitReference(cycle_time_s=3.0, range_of_motion_rad=2.0),
            stiffness_nm_per_rad=5000.0,
            damping_nm_s_per_rad=0.0,
            max_torque_nm=84.0,
            tolerated_torque_nm=84.0,
        ),
    }
    walker = table[PatientBehaviour.WALKER]
    assert isinstance(walker, WalkerParameters)
    table[PatientBehaviour.FATIGUING] = FatiguingParameters(walker=walker)  # fresh, at first
    return make_patient(behaviour, table[behaviour])


@pytest.mark.parametrize("thigh_rad", [THIGH_STANDING_RAD, THIGH_SEATED_RAD], ids=["standing", "seated"])
@pytest.mark.parametrize("towards_extension", [True, False], ids=["extension stop", "flexion stop"])
@pytest.mark.parametrize(
    "behaviour", [b for b in PatientBehaviour if b is not PatientBehaviour.HELD], ids=lambda b: b.value
)
def test_the_stops_hold_the_knee_in_the_device_range(
    behaviour: PatientBehaviour, towards_extension: bool, thigh_rad: float
) -> None:
    sign = -1.0 if towards_extension else 1.0
    edge = DEVICE_KNEE_MIN_RAD if towards_extension else DEVICE_KNEE_MAX_RAD
    o = SimulatedOrthosis(default_parameters(3), knee_angle_rad=edge, thigh_angle_rad=thigh_rad)
    o.inject_spring_break()
    o.set_patient(_WithSpring(_strongest(behaviour, towards_extension), sign * TRIP_NM))
    o._onset_since_s = -float("inf")  # at full strength from the first step
    if behaviour in (PatientBehaviour.WALKER, PatientBehaviour.FATIGUING):
        # The walker's gait starts where it is nearest this stop, not at heel strike: its own
        # swing then arrives at the other stop at gait speed.
        model = o.patient.patient  # type: ignore[attr-defined]
        gait = getattr(model, "patient", model).params.gait
        grid = [i / 1000.0 for i in range(1000)]
        nearest = (min if towards_extension else max)(grid, key=gait.angle_rad)
        o._patient_since_s = -nearest * gait.cycle_time_s
    o.knee_velocity_rad_per_s = sign * DEVICE_KNEE_SPEED_LIMIT_RAD_PER_S
    low, high = edge, edge
    for _ in range(2000):  # 2 s
        o.step(0.001)
        low, high = min(low, o.true_knee_angle_rad), max(high, o.true_knee_angle_rad)
    assert low > DEVICE_KNEE_MIN_RAD - MARGIN_RAD and high < DEVICE_KNEE_MAX_RAD + MARGIN_RAD, (low, high)
