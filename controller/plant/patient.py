"""Simulated patients: the muscle torque a person puts on the knee, every physics step.

Each behaviour of controller.modes.PatientBehaviour is a small model with its parameters in a frozen
dataclass. `torque_nm(t, knee, velocity)` is the human torque (positive flexes); `constrains_leg`
says the knee is held still (I_H -> infinity, Kong 2009 Case 2); `gait_progress(t)` is the ground
truth of the walker's gait cycle (None for the others).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Protocol

from controller.control.gait_reference import GaitReference
from controller.errors import ConfigurationError
from controller.modes import PatientBehaviour


def _check(name: str, value: float, low: float, high: float) -> None:
    if not (math.isfinite(value) and low <= value <= high):
        raise ConfigurationError(f"{name}={value}: must be finite, within [{low}, {high}]")


def _clip(value: float, limit: float) -> float:
    return limit if value > limit else -limit if value < -limit else value


class Patient(Protocol):
    behaviour: PatientBehaviour

    @property
    def constrains_leg(self) -> bool: ...

    def torque_nm(self, t_s: float, knee_angle_rad: float, knee_velocity_rad_per_s: float) -> float: ...

    def gait_progress(self, t_s: float) -> float | None: ...


# -- held -----------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class HeldParameters:
    """The leg held still (the torque-tracking test with movement constraint, CEP 2015 Fig. 19a)."""


class HeldPatient:
    behaviour = PatientBehaviour.HELD

    def __init__(self, params: HeldParameters | None = None) -> None:
        self.params = params or HeldParameters()

    @property
    def constrains_leg(self) -> bool:
        return True

    def torque_nm(self, t_s: float, knee_angle_rad: float, knee_velocity_rad_per_s: float) -> float:
        return 0.0  # the constraint takes whatever the spring gives

    def gait_progress(self, t_s: float) -> float | None:
        return None


# -- compliant ------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class CompliantParameters:
    """A relaxed leg that goes where the orthosis takes it (CEP 2015 Fig. 19b): residual tone only."""

    tone_stiffness_nm_per_rad: float = 0.0  # resting muscle tone about `rest_angle_rad`
    rest_angle_rad: float = 0.0

    def __post_init__(self) -> None:
        _check("tone_stiffness_nm_per_rad", self.tone_stiffness_nm_per_rad, 0.0, 50.0)
        _check("rest_angle_rad", self.rest_angle_rad, -0.1, 2.0)


class CompliantPatient:
    behaviour = PatientBehaviour.COMPLIANT

    def __init__(self, params: CompliantParameters | None = None) -> None:
        self.params = params or CompliantParameters()

    @property
    def constrains_leg(self) -> bool:
        return False

    def torque_nm(self, t_s: float, knee_angle_rad: float, knee_velocity_rad_per_s: float) -> float:
        p = self.params
        return -p.tone_stiffness_nm_per_rad * (knee_angle_rad - p.rest_angle_rad)

    def gait_progress(self, t_s: float) -> float | None:
        return None


# -- resisting ------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class ResistingParameters:
    """Muscles as a stiff PD towards the patient's own intended angle (CEP 2015 Fig. 21b, 19a).

    Strength is capped at `max_torque_nm` (a knee extensor/flexor effort a patient can sustain).
    """

    intended_angle_rad: float = 0.0
    stiffness_nm_per_rad: float = 300.0
    damping_nm_s_per_rad: float = 8.0
    max_torque_nm: float = 40.0

    def __post_init__(self) -> None:
        _check("intended_angle_rad", self.intended_angle_rad, -0.1, 2.0)
        _check("stiffness_nm_per_rad", self.stiffness_nm_per_rad, 0.0, 2000.0)
        _check("damping_nm_s_per_rad", self.damping_nm_s_per_rad, 0.0, 100.0)
        _check("max_torque_nm", self.max_torque_nm, 0.0, 200.0)


def _pd(
    stiffness: float, damping: float, limit: float, target: float, target_vel: float, q: float, v: float
) -> float:
    return _clip(stiffness * (target - q) + damping * (target_vel - v), limit)


class ResistingPatient:
    behaviour = PatientBehaviour.RESISTING

    def __init__(self, params: ResistingParameters | None = None) -> None:
        self.params = params or ResistingParameters()

    @property
    def constrains_leg(self) -> bool:
        return False

    def torque_nm(self, t_s: float, knee_angle_rad: float, knee_velocity_rad_per_s: float) -> float:
        p = self.params
        return _pd(
            p.stiffness_nm_per_rad,
            p.damping_nm_s_per_rad,
            p.max_torque_nm,
            p.intended_angle_rad,
            0.0,
            knee_angle_rad,
            knee_velocity_rad_per_s,
        )

    def gait_progress(self, t_s: float) -> float | None:
        return None


# -- treadmill walker -----------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class WalkerParameters:
    """A person walking on a treadmill, the knee following a normal gait profile (CEP 2015 Fig. 18).

    The muscles track the profile with a stiff PD; `gait` sets cycle time and range of motion.
    """

    gait: GaitReference = field(default_factory=lambda: GaitReference(cycle_time_s=3.0))
    stiffness_nm_per_rad: float = 600.0
    damping_nm_s_per_rad: float = 20.0
    max_torque_nm: float = 80.0

    def __post_init__(self) -> None:
        _check("stiffness_nm_per_rad", self.stiffness_nm_per_rad, 0.0, 5000.0)
        _check("damping_nm_s_per_rad", self.damping_nm_s_per_rad, 0.0, 200.0)
        _check("max_torque_nm", self.max_torque_nm, 0.0, 300.0)


class WalkerPatient:
    behaviour = PatientBehaviour.WALKER

    def __init__(self, params: WalkerParameters | None = None) -> None:
        self.params = params or WalkerParameters()

    @property
    def constrains_leg(self) -> bool:
        return False

    def intended_angle_rad(self, t_s: float) -> float:
        g = self.params.gait
        return g.angle_rad(g.progress_at(t_s))

    def torque_nm(self, t_s: float, knee_angle_rad: float, knee_velocity_rad_per_s: float) -> float:
        p = self.params
        _progress, angle, velocity = p.gait.at_time(t_s)
        return _pd(
            p.stiffness_nm_per_rad,
            p.damping_nm_s_per_rad,
            p.max_torque_nm,
            angle,
            velocity,
            knee_angle_rad,
            knee_velocity_rad_per_s,
        )

    def gait_progress(self, t_s: float) -> float | None:
        return self.params.gait.progress_at(t_s)


# -- spastic --------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class SpasticParameters:
    """Velocity-dependent catch: above `threshold_rad_per_s` the stretch reflex resists sharply.

    tau = -sgn(v) min(max_torque, gain (|v| - threshold)^2 / threshold), zero below the threshold
    (a quadratic onset: the catch rises sharply but continuously).
    """

    threshold_rad_per_s: float = 1.0
    gain_nm_s_per_rad: float = 15.0
    max_torque_nm: float = 25.0
    rest_angle_rad: float = 0.0
    tone_stiffness_nm_per_rad: float = 0.0

    def __post_init__(self) -> None:
        _check("threshold_rad_per_s", self.threshold_rad_per_s, 0.05, 20.0)
        _check("gain_nm_s_per_rad", self.gain_nm_s_per_rad, 0.0, 500.0)
        _check("max_torque_nm", self.max_torque_nm, 0.0, 200.0)
        _check("rest_angle_rad", self.rest_angle_rad, -0.1, 2.0)
        _check("tone_stiffness_nm_per_rad", self.tone_stiffness_nm_per_rad, 0.0, 50.0)


class SpasticPatient:
    behaviour = PatientBehaviour.SPASTIC

    def __init__(self, params: SpasticParameters | None = None) -> None:
        self.params = params or SpasticParameters()

    @property
    def constrains_leg(self) -> bool:
        return False

    def torque_nm(self, t_s: float, knee_angle_rad: float, knee_velocity_rad_per_s: float) -> float:
        p = self.params
        tau = -p.tone_stiffness_nm_per_rad * (knee_angle_rad - p.rest_angle_rad)
        speed = abs(knee_velocity_rad_per_s)
        if speed > p.threshold_rad_per_s:
            excess = speed - p.threshold_rad_per_s
            catch = min(p.max_torque_nm, p.gain_nm_s_per_rad * excess * excess / p.threshold_rad_per_s)
            tau -= math.copysign(catch, knee_velocity_rad_per_s)
        return tau

    def gait_progress(self, t_s: float) -> float | None:
        return None


# -- fatiguing ------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class FatiguingParameters:
    """A resisting patient whose effort fades: strength = floor + (1 - floor) exp(-t / time_constant)."""

    resisting: ResistingParameters = field(default_factory=ResistingParameters)
    time_constant_s: float = 180.0
    floor_fraction: float = 0.2

    def __post_init__(self) -> None:
        _check("time_constant_s", self.time_constant_s, 1.0, 7200.0)
        _check("floor_fraction", self.floor_fraction, 0.0, 1.0)


class FatiguingPatient:
    behaviour = PatientBehaviour.FATIGUING

    def __init__(self, params: FatiguingParameters | None = None) -> None:
        self.params = params or FatiguingParameters()

    @property
    def constrains_leg(self) -> bool:
        return False

    def strength_fraction(self, t_s: float) -> float:
        p = self.params
        return p.floor_fraction + (1.0 - p.floor_fraction) * math.exp(-max(t_s, 0.0) / p.time_constant_s)

    def torque_nm(self, t_s: float, knee_angle_rad: float, knee_velocity_rad_per_s: float) -> float:
        r = self.params.resisting
        s = self.strength_fraction(t_s)
        return s * _pd(
            r.stiffness_nm_per_rad,
            r.damping_nm_s_per_rad,
            r.max_torque_nm,
            r.intended_angle_rad,
            0.0,
            knee_angle_rad,
            knee_velocity_rad_per_s,
        )

    def gait_progress(self, t_s: float) -> float | None:
        return None


PatientParameters = (
    HeldParameters
    | CompliantParameters
    | ResistingParameters
    | WalkerParameters
    | SpasticParameters
    | FatiguingParameters
)


def make_patient(behaviour: PatientBehaviour, params: PatientParameters | None = None) -> Patient:
    """The patient model for a behaviour, with default or given parameters (checked against it)."""
    table: dict[PatientBehaviour, tuple[type, type]] = {
        PatientBehaviour.HELD: (HeldPatient, HeldParameters),
        PatientBehaviour.COMPLIANT: (CompliantPatient, CompliantParameters),
        PatientBehaviour.RESISTING: (ResistingPatient, ResistingParameters),
        PatientBehaviour.WALKER: (WalkerPatient, WalkerParameters),
        PatientBehaviour.SPASTIC: (SpasticPatient, SpasticParameters),
        PatientBehaviour.FATIGUING: (FatiguingPatient, FatiguingParameters),
    }
    try:
        cls, params_cls = table[PatientBehaviour(behaviour)]
    except (KeyError, ValueError):
        raise ConfigurationError(f"behaviour={behaviour!r}: not a patient behaviour") from None
    if params is not None and not isinstance(params, params_cls):
        raise ConfigurationError(
            f"params: {type(params).__name__} given for behaviour {behaviour.value}, "
            f"{params_cls.__name__} expected"
        )
    patient: Patient = cls(params)
    return patient


_PARAMETER_CLASSES: dict[PatientBehaviour, type] = {
    PatientBehaviour.HELD: HeldParameters,
    PatientBehaviour.COMPLIANT: CompliantParameters,
    PatientBehaviour.RESISTING: ResistingParameters,
    PatientBehaviour.WALKER: WalkerParameters,
    PatientBehaviour.SPASTIC: SpasticParameters,
    PatientBehaviour.FATIGUING: FatiguingParameters,
}
#: The walker's gait is given by these two numbers on the link (the rest of GaitReference is fixed).
_WALKER_GAIT_FIELDS = ("cycle_time_s", "range_of_motion_rad")


def patient_parameters(behaviour: PatientBehaviour, values: Mapping[str, float]) -> PatientParameters:
    """Parameters from plain numbers (the trainee console, tests); unknown names are refused."""
    params_cls = _PARAMETER_CLASSES[PatientBehaviour(behaviour)]
    names = {f.name for f in fields(params_cls)}
    allowed = (names - {"gait"}) | (set(_WALKER_GAIT_FIELDS) if "gait" in names else set())
    kwargs: dict[str, object] = {}
    gait: dict[str, float] = {}
    for name, value in values.items():
        if name not in allowed:
            raise ConfigurationError(
                f"{name}: not a parameter of the {behaviour.value} patient (one of {sorted(allowed)})"
            )
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise ConfigurationError(f"{name}={value!r}: must be a finite number")
        if name in _WALKER_GAIT_FIELDS:
            gait[name] = float(value)
        else:
            kwargs[name] = float(value)
    if gait:
        kwargs["gait"] = GaitReference(**{"cycle_time_s": 3.0, **gait})
    result: PatientParameters = params_cls(**kwargs)
    return result
