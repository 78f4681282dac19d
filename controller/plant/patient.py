"""Simulated patients: the muscle torque a person puts on the knee, every physics step.

Each behaviour of controller.modes.PatientBehaviour is a small model with its parameters in a frozen
dataclass. `torque_nm(t, knee, velocity)` is the human torque (positive flexes); `constrains_leg`
says the knee is held still (I_H -> infinity, Kong 2009 Case 2); `gait_progress(t)` is the ground
truth of the walker's gait cycle (None for the others).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from typing import Protocol

from controller.contract.motion import ImposedMotion, smoothstep
from controller.control.gait_reference import GaitReference
from controller.errors import ConfigurationError
from controller.modes import PatientBehaviour
from controller.plant.fatigue import FatiguedPatient, FatigueParameters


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


#: Winter's reference subject (Winter 2009, Biomechanics and Motor Control of Human Movement, 4th
#: ed., ch. 4): the same 70 kg the plant's shank and foot are scaled to (plant/parameters.py).
WALKER_BODY_MASS_KG = 70.0
#: Peak knee moment of normal walking on level ground, N m/kg (Winter 2009, Appendix A; Winter 1991,
#: The Biomechanics and Motor Control of Human Gait): 0.3-0.7 in stance, where the knee carries the
#: body weight, 0.2-0.3 in swing. The simulated shank carries no body weight (no ground reaction), so
#: the walker's strongest effort is the swing level.
WALKER_PEAK_MOMENT_NM_PER_KG = 0.25


@dataclass(frozen=True, slots=True)
class WalkerParameters:
    """A person walking on a treadmill, the knee following a normal gait profile (CEP 2015 Fig. 18).

    The muscles track the profile with a PD whose effort is capped at the peak knee moment of normal
    walking (`max_torque_nm`, Winter's 0.25 N m/kg of swing for 70 kg). A person who meets a large
    interaction torque does not keep pushing into it: when the knee stops following (the perceived
    lag, |intended - knee| low-passed over `reaction_time_s`, exceeds `lag_tolerance_rad`) the walker
    yields within a reaction time, keeping its sustained effort (|PD| low-passed the same way) at
    `tolerated_torque_nm`; once the knee follows again it returns to full effort over
    `resume_time_s`. Reaction time: voluntary responses to an unexpected perturbation of the leg
    begin 100-200 ms after it (long-latency and voluntary components; e.g. Nashner 1976, Exp. Brain
    Res. 26: 59-72, for the leg in stance), hence 0.15 s. `gait` sets cycle time and range of motion.
    """

    gait: GaitReference = field(default_factory=lambda: GaitReference(cycle_time_s=3.0))
    stiffness_nm_per_rad: float = 600.0
    damping_nm_s_per_rad: float = 20.0
    max_torque_nm: float = WALKER_PEAK_MOMENT_NM_PER_KG * WALKER_BODY_MASS_KG
    # A light push kept up against a knee that does not move (a sixth of the peak): a stopped or
    # unpowered orthosis then stays below the 12 N m trip (tests/controller/plant/test_walker_yields.py).
    tolerated_torque_nm: float = 3.0
    # Walking freely the PD lags the profile by under 0.03 rad (10 N m at 600 N m/rad).
    lag_tolerance_rad: float = 0.08
    reaction_time_s: float = 0.15
    resume_time_s: float = 3.0  # about one gait cycle
    # A walker chosen while seated first stands up (plant/stand_up.py): its knee taken from where it
    # is to the gait's heel strike over this time, its gait starting after. 0: it walks at once.
    stand_up_s: float = 0.0

    def __post_init__(self) -> None:
        _check("stiffness_nm_per_rad", self.stiffness_nm_per_rad, 0.0, 5000.0)
        _check("damping_nm_s_per_rad", self.damping_nm_s_per_rad, 0.0, 200.0)
        # At most Winter's stance peak, 0.7 N m/kg of a heavy (120 kg) subject.
        _check("max_torque_nm", self.max_torque_nm, 0.0, 0.7 * 120.0)
        _check("tolerated_torque_nm", self.tolerated_torque_nm, 0.0, 0.7 * 120.0)  # >= max: never yields
        _check("lag_tolerance_rad", self.lag_tolerance_rad, 0.01, 1.0)
        _check("reaction_time_s", self.reaction_time_s, 0.01, 1.0)
        _check("resume_time_s", self.resume_time_s, 0.05, 10.0)
        _check("stand_up_s", self.stand_up_s, 0.0, 10.0)


class WalkerPatient:
    """See WalkerParameters. The yield state advances with the times `torque_nm` is called at (the
    physics sub-steps); a time earlier than the last call (a new run) starts afresh."""

    behaviour = PatientBehaviour.WALKER

    def __init__(self, params: WalkerParameters | None = None) -> None:
        self.params = params or WalkerParameters()
        self._last_t_s = -math.inf
        self._perceived_effort_nm = 0.0
        self._perceived_lag_rad = 0.0
        self.effort_fraction = 1.0  # 1 = full effort; below 1 while yielding
        self._stand_from_rad: float | None = None  # the knee where the stand-up began

    @property
    def constrains_leg(self) -> bool:
        return False

    def intended(self, t_s: float, knee_angle_rad: float) -> tuple[float, float]:
        """Where the walker means its knee to be at its own time `t_s`: angle and velocity."""
        p = self.params
        if t_s < p.stand_up_s:
            if self._stand_from_rad is None:
                self._stand_from_rad = knee_angle_rad
            heel_strike = p.gait.angle_rad(0.0)
            return smoothstep(self._stand_from_rad, heel_strike, t_s / p.stand_up_s, p.stand_up_s)
        _progress, angle, velocity = p.gait.at_time(t_s - p.stand_up_s)
        return angle, velocity

    def intended_angle_rad(self, t_s: float) -> float:
        g = self.params.gait
        return g.angle_rad(g.progress_at(t_s - self.params.stand_up_s))

    def torque_nm(self, t_s: float, knee_angle_rad: float, knee_velocity_rad_per_s: float) -> float:
        p = self.params
        angle, velocity = self.intended(t_s, knee_angle_rad)
        lag = angle - knee_angle_rad
        intent = _pd(
            p.stiffness_nm_per_rad,
            p.damping_nm_s_per_rad,
            p.max_torque_nm,
            angle,
            velocity,
            knee_angle_rad,
            knee_velocity_rad_per_s,
        )
        dt = t_s - self._last_t_s
        if not dt >= 0.0:  # an earlier time: a new run
            self._perceived_effort_nm = self._perceived_lag_rad = 0.0
            self.effort_fraction = 1.0
            self._stand_from_rad = None
            dt = 0.0
        elif dt == math.inf:  # the first call
            dt = 0.0
        self._last_t_s = t_s
        a = min(1.0, dt / p.reaction_time_s)
        effort = self._perceived_effort_nm
        effort += a * (abs(intent) - effort)
        self._perceived_effort_nm = effort
        self._perceived_lag_rad += a * (abs(lag) - self._perceived_lag_rad)
        fraction = self.effort_fraction
        if self._perceived_lag_rad > p.lag_tolerance_rad and effort > p.tolerated_torque_nm:
            fraction = min(fraction, p.tolerated_torque_nm / effort)  # yields
        elif fraction < 1.0:
            fraction = min(1.0, fraction + dt / p.resume_time_s)  # the knee follows again
        self.effort_fraction = fraction
        return fraction * intent

    def gait_progress(self, t_s: float) -> float | None:
        if t_s < self.params.stand_up_s:
            return None  # standing up, not walking yet
        return self.params.gait.progress_at(t_s - self.params.stand_up_s)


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
    """The treadmill walker who tires (the fatigue: plant/fatigue.py)."""

    walker: WalkerParameters = field(default_factory=WalkerParameters)
    fatigue: FatigueParameters = field(default_factory=FatigueParameters)


def fatiguing_walker(params: FatiguingParameters | None = None) -> FatiguedPatient:
    p = params or FatiguingParameters()
    return FatiguedPatient(WalkerPatient(p.walker), p.fatigue)


PatientParameters = (
    HeldParameters
    | CompliantParameters
    | ResistingParameters
    | WalkerParameters
    | SpasticParameters
    | FatiguingParameters
)


#: Behaviours that walk on the treadmill, and therefore stand (thigh vertical, 0 rad). A walker left
#: in the seated posture of an earlier calibration (the shank hanging under 10.9 N m of gravity,
#: more than the walker's tolerated effort) could never take its first step.
STANDING_BEHAVIOURS = frozenset({PatientBehaviour.WALKER, PatientBehaviour.FATIGUING})


def make_patient(behaviour: PatientBehaviour, params: PatientParameters | None = None) -> Patient:
    """The patient model for a behaviour, with default or given parameters (checked against it)."""
    table: dict[PatientBehaviour, tuple[Callable[..., Patient], type]] = {
        PatientBehaviour.HELD: (HeldPatient, HeldParameters),
        PatientBehaviour.COMPLIANT: (CompliantPatient, CompliantParameters),
        PatientBehaviour.RESISTING: (ResistingPatient, ResistingParameters),
        PatientBehaviour.WALKER: (WalkerPatient, WalkerParameters),
        PatientBehaviour.SPASTIC: (SpasticPatient, SpasticParameters),
        PatientBehaviour.FATIGUING: (fatiguing_walker, FatiguingParameters),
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


def _number(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigurationError(f"{name}={value!r}: must be a finite number")
    return float(value)


def patient_parameters(behaviour: PatientBehaviour, values: Mapping[str, object]) -> PatientParameters:
    """Parameters from plain numbers (the trainee console, tests); unknown names are refused."""
    params_cls = _PARAMETER_CLASSES[PatientBehaviour(behaviour)]
    if params_cls is FatiguingParameters:  # the fatigue's own numbers; the rest are the walker's
        own = {f.name for f in fields(FatigueParameters)}
        fatigue = {n: _number(n, v) for n, v in values.items() if n in own}
        rest = {n: v for n, v in values.items() if n not in own}
        walker = patient_parameters(PatientBehaviour.WALKER, rest)
        assert isinstance(walker, WalkerParameters)
        return FatiguingParameters(walker, FatigueParameters(**fatigue))
    names = {f.name for f in fields(params_cls)}
    allowed = (names - {"gait"}) | (set(_WALKER_GAIT_FIELDS) if "gait" in names else set())
    kwargs: dict[str, object] = {}
    gait: dict[str, float] = {}
    for name, value in values.items():
        if name not in allowed:
            raise ConfigurationError(
                f"{name}: not a parameter of the {behaviour.value} patient (one of {sorted(allowed)})"
            )
        if name in _WALKER_GAIT_FIELDS:
            gait[name] = _number(name, value)
        else:
            kwargs[name] = _number(name, value)
    if gait:
        kwargs["gait"] = GaitReference(**{"cycle_time_s": 3.0, **gait})
    result: PatientParameters = params_cls(**kwargs)
    return result


# -- imposed motion (the motions themselves: controller/contract/motion.py) ------------------------

#: Stiffness and damping of the drive that imposes a motion: stiff enough that the orthosis' own
#: torque (some N m) moves the knee off the profile by a few mrad only.
IMPOSING_STIFFNESS_NM_PER_RAD = 3000.0
IMPOSING_DAMPING_NM_S_PER_RAD = 50.0


class ImposedMotionPatient:
    """A stiff PD that drags the knee along a profile: the second motor of Kong 2009 sec. V-B, or a
    person imposing oscillations on the output shaft (CEP 2015 sec. 4.4).

    `profile(t)` gives angle and velocity at the patient's own time t (from its selection) minus
    `start_s`. With `approach_s` > 0 the knee is first taken smoothly from the angle it has at the
    first step to profile(0) and the profile runs from `approach_s` on.
    """

    behaviour = PatientBehaviour.RESISTING  # a resisting patient whose intent is the test profile
    engages_at_once = True  # a drive, not a person: no fade-in of its torque (plant.orthosis)

    def __init__(
        self,
        profile: Callable[[float], tuple[float, float]],
        start_s: float = 0.0,
        *,
        approach_s: float = 0.0,
        stiffness_nm_per_rad: float = IMPOSING_STIFFNESS_NM_PER_RAD,
        damping_nm_s_per_rad: float = IMPOSING_DAMPING_NM_S_PER_RAD,
    ) -> None:
        _check("approach_s", approach_s, 0.0, 30.0)
        self.profile = profile
        self.start_s = start_s
        self.approach_s = approach_s
        self.stiffness_nm_per_rad = stiffness_nm_per_rad
        self.damping_nm_s_per_rad = damping_nm_s_per_rad
        self._approach_from_rad: float | None = None
        self._approach_to_rad = profile(0.0)[0] if approach_s > 0.0 else 0.0

    @property
    def constrains_leg(self) -> bool:
        return False

    def target(self, t_s: float, knee_angle_rad: float) -> tuple[float, float]:
        """Where the drive takes the knee at time `t_s`: angle and velocity."""
        t = t_s - self.start_s
        if t < self.approach_s:
            if self._approach_from_rad is None:
                self._approach_from_rad = knee_angle_rad
            return smoothstep(
                self._approach_from_rad, self._approach_to_rad, t / self.approach_s, self.approach_s
            )
        return self.profile(t - self.approach_s)

    def torque_nm(self, t_s: float, knee_angle_rad: float, knee_velocity_rad_per_s: float) -> float:
        angle, velocity = self.target(t_s, knee_angle_rad)
        return self.stiffness_nm_per_rad * (angle - knee_angle_rad) + self.damping_nm_s_per_rad * (
            velocity - knee_velocity_rad_per_s
        )

    def gait_progress(self, t_s: float) -> float | None:
        return None


def imposed_motion_patient(motion: ImposedMotion) -> ImposedMotionPatient:
    """The simulated drive that imposes `motion`, approach first (its time starts at selection)."""
    return ImposedMotionPatient(motion.at, approach_s=motion.approach_s)
