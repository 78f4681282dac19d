"""A seated patient who is set walking stands up first: the walker's parameters for the rise.

The simulated EPOS node (controller/device/sim_node.py) turns the thigh upright over the same time
(SimulatedOrthosis.set_thigh_angle's `over_s`), so the patient is never set upright mid-stride
with the knee where the seat left it.
"""

from __future__ import annotations

from dataclasses import replace

from controller.errors import ConfigurationError
from controller.modes import PatientBehaviour
from controller.plant.patient import FatiguingParameters, PatientParameters, WalkerParameters

#: Sit-to-stand: five rises and sits take elders 11-15 s (the five-repetition sit-to-stand test,
#: Bohannon 2006, Percept. Mot. Skills 103: 215-222), a rise 1-1.5 s; a patient in rehabilitation
#: rises slower, so 2 s: the thigh turns upright and the knee extends to the gait's heel strike.
STAND_UP_S = 2.0
#: A thigh within this of the vertical is standing already: the walker steps off at once.
STANDING_TOLERANCE_RAD = 0.1


def sit_to_stand(behaviour: PatientBehaviour, params: PatientParameters | None) -> PatientParameters:
    """The walking behaviour's parameters for a patient who first stands up from a seat (STAND_UP_S)."""
    if behaviour is PatientBehaviour.FATIGUING:
        p = params if isinstance(params, FatiguingParameters) else FatiguingParameters()
        return replace(p, walker=replace(p.walker, stand_up_s=STAND_UP_S))
    if behaviour is PatientBehaviour.WALKER:
        w = params if isinstance(params, WalkerParameters) else WalkerParameters()
        return replace(w, stand_up_s=STAND_UP_S)
    raise ConfigurationError(f"behaviour={behaviour.value}: only a walker stands up")
