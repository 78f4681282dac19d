"""Knee motions imposed on the output for a characterization test, as plain values.

The excitation of CEP 2015 sec. 4.4 (a person oscillating the output shaft) and of Kong 2009
sec. V-B (a second, stiff motor driving the output at constant speeds). The same description drives
the lockstep twin, the simulator's imposing patient (`motion_to_wire` / `motion_from_wire` over its
control endpoint) and the backend's re-check of what the controller asks for.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields

from controller.contract.errors import ConfigurationError


def _check(name: str, value: float, low: float, high: float) -> None:
    if not (math.isfinite(value) and low <= value <= high):
        raise ConfigurationError(f"{name}={value}: must be finite, within [{low}, {high}]")


#: Time of the smooth move from wherever the knee is to the motion's first angle, s.
DEFAULT_APPROACH_S = 2.0


def smoothstep(start: float, end: float, u: float, duration_s: float) -> tuple[float, float]:
    """Angle and velocity of a C1 move from `start` to `end`, u = elapsed / duration in [0, 1]."""
    u = min(max(u, 0.0), 1.0)
    span = end - start
    return start + span * (3.0 * u * u - 2.0 * u**3), span * 6.0 * u * (1.0 - u) / duration_s


@dataclass(frozen=True, slots=True)
class AngleChirpMotion:
    """Knee angle centre + amplitude sin(phi(t)), phi a linear up-down sweep start -> stop -> start
    in `sweep_s`, repeated: the imposed oscillation of CEP 2015 sec. 4.4 (Fig. 16, 17). With
    start_hz == stop_hz it is a sine. The phase is that of controller.identify.signals.ChirpSpec
    (the torque chirp of sec. 4.3.1), evaluated at any time rather than on the loop's grid.
    """

    centre_rad: float = 0.5
    amplitude_rad: float = 0.05
    start_hz: float = 0.0
    stop_hz: float = 8.0
    sweep_s: float = 40.0
    repetitions: int = 2
    approach_s: float = DEFAULT_APPROACH_S

    def __post_init__(self) -> None:
        _check("centre_rad", self.centre_rad, 0.0, 1.8)
        _check("amplitude_rad", self.amplitude_rad, 0.0, 0.5)
        _check("stop_hz", self.stop_hz, 0.01, 50.0)
        _check("start_hz", self.start_hz, 0.0, self.stop_hz)
        _check("sweep_s", self.sweep_s, 0.1, 600.0)
        _check("repetitions", self.repetitions, 1, 100)
        _check("approach_s", self.approach_s, 0.0, 30.0)
        if self.repetitions != int(self.repetitions):
            raise ConfigurationError(f"repetitions={self.repetitions}: must be a whole number")
        low, high = self.centre_rad - self.amplitude_rad, self.centre_rad + self.amplitude_rad
        if not (low >= 0.0 and high <= 1.8):
            raise ConfigurationError(
                f"centre_rad={self.centre_rad}, amplitude_rad={self.amplitude_rad}: the knee must stay "
                "within [0, 1.8] rad"
            )

    @property
    def duration_s(self) -> float:
        """Length of the oscillation (the approach not included)."""
        return self.sweep_s * self.repetitions

    def start_angle_rad(self) -> float:
        return self.centre_rad

    def at(self, t_s: float) -> tuple[float, float]:
        """Angle and velocity `t_s` after the oscillation began; held at the centre outside it."""
        if t_s < 0.0 or t_s >= self.duration_s:
            return self.centre_rad, 0.0
        half = self.sweep_s / 2.0
        f0, f1 = self.start_hz, self.stop_hz
        tau = math.fmod(t_s, self.sweep_s)
        if tau < half:
            phase = 2.0 * math.pi * (f0 * tau + (f1 - f0) * tau * tau / (2.0 * half))
            freq = f0 + (f1 - f0) * tau / half
        else:
            # The down sweep continues the phase of the up sweep (angle and velocity continuous).
            d = tau - half
            turn = f0 * half + (f1 - f0) * half / 2.0
            phase = 2.0 * math.pi * (turn + f1 * d + (f0 - f1) * d * d / (2.0 * half))
            freq = f1 + (f0 - f1) * d / half
        a = self.amplitude_rad
        return self.centre_rad + a * math.sin(phase), a * 2.0 * math.pi * freq * math.cos(phase)


@dataclass(frozen=True, slots=True)
class Stroke:
    """One constant-velocity stroke with a trapezoid of velocity (accelerate, cruise, decelerate)."""

    start_s: float  # from the beginning of the stroke sequence
    start_rad: float
    velocity_rad_per_s: float  # signed cruise velocity
    ramp_s: float  # acceleration (and deceleration) time
    cruise_s: float

    @property
    def duration_s(self) -> float:
        return self.cruise_s + 2.0 * self.ramp_s

    def at(self, t_s: float) -> tuple[float, float]:
        """Knee angle and velocity `t_s` after the stroke began."""
        v, tr, tc = self.velocity_rad_per_s, self.ramp_s, self.cruise_s
        a = v / tr
        if t_s < tr:
            t_s = max(t_s, 0.0)
            return self.start_rad + 0.5 * a * t_s * t_s, a * t_s
        if t_s < tr + tc:
            return self.start_rad + 0.5 * v * tr + v * (t_s - tr), v
        u = min(t_s - tr - tc, tr)
        return self.start_rad + 0.5 * v * tr + v * tc + v * u - 0.5 * a * u * u, v - a * u


@dataclass(frozen=True, slots=True)
class VelocityStrokeMotion:
    """Strokes between two knee angles, one pair (flex, extend) per speed, each a trapezoid of
    velocity at `acceleration_rad_per_s2`: the second motor of Kong 2009 sec. V-B (Fig. 17)."""

    speeds_rad_per_s: tuple[float, ...] = (0.25, 0.5, 1.0, 1.5, 2.0)
    low_angle_rad: float = 0.2
    high_angle_rad: float = 1.4
    acceleration_rad_per_s2: float = 10.0
    approach_s: float = DEFAULT_APPROACH_S
    # Built once: `at` runs on every physics step of the simulator.
    _strokes: tuple[Stroke, ...] = field(init=False, repr=False, compare=False, default=())

    def __post_init__(self) -> None:
        if not self.speeds_rad_per_s or len(self.speeds_rad_per_s) > 20:
            raise ConfigurationError("speeds_rad_per_s: must hold 1 to 20 speeds")
        for v in self.speeds_rad_per_s:
            _check("speeds_rad_per_s", v, 0.05, 4.0)
        _check("low_angle_rad", self.low_angle_rad, 0.0, 1.8)
        _check("high_angle_rad", self.high_angle_rad, 0.0, 1.8)
        if self.high_angle_rad <= self.low_angle_rad:
            raise ConfigurationError(
                f"high_angle_rad={self.high_angle_rad}: must be above low_angle_rad={self.low_angle_rad}"
            )
        _check("acceleration_rad_per_s2", self.acceleration_rad_per_s2, 0.5, 200.0)
        _check("approach_s", self.approach_s, 0.0, 30.0)
        span = self.high_angle_rad - self.low_angle_rad
        for v in self.speeds_rad_per_s:
            if span / v <= v / self.acceleration_rad_per_s2:
                raise ConfigurationError(
                    f"speeds_rad_per_s: {v} rad/s is not reached over {span:.2f} rad at "
                    f"acceleration_rad_per_s2={self.acceleration_rad_per_s2}"
                )
        object.__setattr__(self, "_strokes", tuple(self._build_strokes()))

    def strokes(self) -> list[Stroke]:
        return list(self._strokes)

    def _build_strokes(self) -> list[Stroke]:
        out: list[Stroke] = []
        t = 0.0
        span = self.high_angle_rad - self.low_angle_rad
        for v in self.speeds_rad_per_s:
            ramp = v / self.acceleration_rad_per_s2
            cruise = span / v - ramp
            for start, vel in ((self.low_angle_rad, v), (self.high_angle_rad, -v)):
                stroke = Stroke(t, start, vel, ramp, cruise)
                out.append(stroke)
                t += stroke.duration_s
        return out

    @property
    def duration_s(self) -> float:
        last = self._strokes[-1]
        return last.start_s + last.duration_s

    def start_angle_rad(self) -> float:
        return self.low_angle_rad

    def at(self, t_s: float) -> tuple[float, float]:
        """Angle and velocity `t_s` after the first stroke began; at rest at the low angle outside."""
        if t_s >= 0.0:
            for stroke in self._strokes:
                if t_s < stroke.start_s + stroke.duration_s:
                    return stroke.at(t_s - stroke.start_s)
        return self.low_angle_rad, 0.0


ImposedMotion = AngleChirpMotion | VelocityStrokeMotion

_MOTION_KINDS: dict[str, type[AngleChirpMotion] | type[VelocityStrokeMotion]] = {
    "angle_chirp": AngleChirpMotion,
    "velocity_strokes": VelocityStrokeMotion,
}


def motion_to_wire(motion: ImposedMotion) -> dict[str, object]:
    """The motion as plain values (msgpack, JSON): {"kind": ..., field: number or list}."""
    kind = "angle_chirp" if isinstance(motion, AngleChirpMotion) else "velocity_strokes"
    out: dict[str, object] = {"kind": kind}
    for f in fields(motion):
        if not f.init:
            continue
        value = getattr(motion, f.name)
        out[f.name] = list(value) if isinstance(value, tuple) else value
    return out


def _wire_number(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigurationError(f"{name}={value!r}: must be a finite number")
    return float(value)


def motion_from_wire(values: Mapping[str, object]) -> ImposedMotion:
    """Inverse of `motion_to_wire`; unknown kinds or names and non-numbers are refused by name."""
    kind = values.get("kind")
    cls = _MOTION_KINDS.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise ConfigurationError(f"kind={kind!r}: must be one of {sorted(_MOTION_KINDS)}")
    names = {f.name for f in fields(cls) if f.init}
    kwargs: dict[str, object] = {}
    for name, value in values.items():
        if name == "kind":
            continue
        if name not in names:
            raise ConfigurationError(f"{name}: not a field of the {kind} motion (one of {sorted(names)})")
        if name == "speeds_rad_per_s":
            if not isinstance(value, list | tuple):
                raise ConfigurationError(f"speeds_rad_per_s={value!r}: must be a list of numbers")
            kwargs[name] = tuple(_wire_number(name, v) for v in value)
        elif name == "repetitions":
            number = _wire_number(name, value)
            if number != int(number):
                raise ConfigurationError(f"repetitions={value!r}: must be a whole number")
            kwargs[name] = int(number)
        else:
            kwargs[name] = _wire_number(name, value)
    motion: ImposedMotion = cls(**kwargs)  # type: ignore[arg-type]
    return motion
