"""The assessment procedure on any DeviceUnderTest: the lockstep twin or the running controller.

The knee starts where it rests inside the allowed range. Range of motion: extend slowly until the
resistance reaches the threshold (or the orthosis torque its cap, or the allowed range its end),
then flex, then extend again the same way: the limits are the last two sweeps' ends. Passive
stiffness: slow sweeps over that range in both directions.
Velocity-dependent resistance: one flexing stroke per speed over the range, each from the
extension limit, braking before the flexion limit, the knee taken back slowly in between. The knee
ends in the middle of the range.
"""

from __future__ import annotations

import math
from typing import Any

from controller.assess.analysis import (
    elastic_curve,
    fit_velocity_resistance,
    resistance_growth,
    stiffness_segments,
    stroke_figures,
)
from controller.assess.knee_motion import Move, MoveEnd, StopCondition, braking_distance_rad, move
from controller.assess.protocol import AssessmentLimits, AssessmentSpec, steps_for
from controller.assess.scales import LIMITS, grade
from controller.contract.enums import AssessmentKind
from controller.errors import CalibrationError
from controller.identify.dut import DeviceUnderTest, DutSample, MotorVelocity
from controller.identify.progress import ProgressCallback, no_progress

#: Range of motion the strokes need beyond their braking, rad.
STROKE_MARGIN_RAD = 0.05
#: Slow sweeps reach their speed in 0.3 s: I a stays under 0.5 N m for a 0.5 kg m^2 shank, and they
#: brake within 0.03 rad of where the resistance stopped them.
SLOW_ACCELERATION_RAD_PER_S2 = 1.0
SLOW_JERK_TIME_S = 0.2
#: Held still first, so that the shank has stopped swinging on the spring.
HOLD_S = 3.0
STIFFNESS_RESIST_FACTOR = 1.5
#: The strokes' acceleration ramps over about one swing of the shank on the spring (0.45 s), which
#: leaves little ringing.
STROKE_JERK_TIME_S = 0.25


class _Run:
    def __init__(self, dut: DeviceUnderTest, spec: AssessmentSpec, limits: AssessmentLimits) -> None:
        self.dut, self.spec, self.limits = dut, spec, limits

    def resistance(self, s: DutSample) -> float:
        return s.measured_torque_nm + self.spec.gravity.torque_nm(s.knee_angle_rad)

    def bounded(
        self, direction: int, low: float, high: float, resist: bool, resist_factor: float = 1.0
    ) -> StopCondition:
        spec = self.spec
        threshold = spec.rom_resistance_nm * resist_factor

        def stop(s: DutSample) -> MoveEnd | None:
            if direction * s.measured_torque_nm >= spec.torque_cap_nm:
                return MoveEnd.TORQUE
            if resist and direction * self.resistance(s) >= threshold:
                return MoveEnd.RESISTANCE
            q = s.knee_angle_rad
            if (direction > 0 and q >= high) or (direction < 0 and q <= low):
                return MoveEnd.RANGE
            return None

        return stop

    def slow(
        self, direction: int, low: float, high: float, *, resist: bool = True, resist_factor: float = 1.0
    ) -> Move:
        # The range ends where braking still stops inside it.
        brake = braking_distance_rad(
            self.spec.slow_speed_rad_per_s, SLOW_ACCELERATION_RAD_PER_S2, SLOW_JERK_TIME_S
        )
        low, high = low + brake, high - brake
        here = self.dut.read().knee_angle_rad
        span = (high - here) if direction > 0 else (here - low)
        timeout = 3.0 + 2.0 * max(span, 0.0) / self.spec.slow_speed_rad_per_s
        return move(
            self.dut,
            direction * self.spec.slow_speed_rad_per_s,
            self.bounded(direction, low, high, resist, resist_factor),
            acceleration_rad_per_s2=SLOW_ACCELERATION_RAD_PER_S2,
            jerk_time_s=SLOW_JERK_TIME_S,
            timeout_s=timeout,
        )


def _reachable_speed(speed: float, span_rad: float, acceleration: float) -> float:
    """The highest speed up to `speed` whose ramp up and braking fit in `span_rad` (bisection)."""
    low, high = 0.0, speed
    for _ in range(40):
        v = 0.5 * (low + high)
        if 2.0 * braking_distance_rad(v, acceleration, STROKE_JERK_TIME_S) + 0.1 * v <= span_rad:
            low = v
        else:
            high = v
    return low


def hold_still(dut: DeviceUnderTest, duration_s: float) -> None:
    dut.apply(MotorVelocity(0.0))
    for _ in range(round(duration_s * dut.loop_rate_hz)):
        dut.step()


def run_assessment(
    dut: DeviceUnderTest,
    spec: AssessmentSpec,
    limits: AssessmentLimits,
    progress: ProgressCallback = no_progress,
) -> dict[str, Any]:
    """Run `spec.kind` and the assessments it needs; the figures as plain values (JSON)."""
    run = _Run(dut, spec, limits)
    steps = steps_for(spec.kind)
    share = 1.0 / len(steps)
    q0 = dut.read().knee_angle_rad
    if not limits.low_rad <= q0 <= limits.high_rad:
        raise CalibrationError(
            f"the knee rests at {math.degrees(q0):.0f} deg, outside the allowed "
            f"[{math.degrees(limits.low_rad):.0f}, {math.degrees(limits.high_rad):.0f}] deg: "
            "seat the patient with the knee inside it"
        )
    hold_still(dut, HOLD_S)
    out: dict[str, Any] = {"kind": spec.kind.value, "gravity_moment_nm": spec.gravity.moment_nm}
    # Range of motion: extend first, so that a knee resting beyond its flexion limit is measured
    # from the other end; the limits are those of the flexing sweep and of the extending one after it.
    progress(0.0, "range of motion: extending slowly until the knee resists")
    run.slow(-1, limits.low_rad, limits.high_rad)
    progress(0.2 * share, "range of motion: flexing slowly until the knee resists")
    flex = run.slow(+1, limits.low_rad, limits.high_rad)
    progress(0.6 * share, "range of motion: extending slowly until the knee resists")
    ext = run.slow(-1, limits.low_rad, limits.high_rad)
    ext_limit, flex_limit = ext.end_angle_rad, flex.end_angle_rad
    out["range_of_motion"] = {
        "extension_limit_rad": ext_limit,
        "flexion_limit_rad": flex_limit,
        "extension_limited_by": ext.ended.value,
        "flexion_limited_by": flex.ended.value,
        "resistance_threshold_nm": spec.rom_resistance_nm,
        "speed_rad_per_s": spec.slow_speed_rad_per_s,
    }
    if flex_limit - ext_limit < 0.1:
        raise CalibrationError(
            f"range of motion {math.degrees(flex_limit - ext_limit):.0f} deg: too small to assess further"
        )
    low, high = ext_limit, flex_limit
    if AssessmentKind.PASSIVE_STIFFNESS in steps:
        up: list[Move] = []
        down: list[Move] = []
        for i in range(spec.stiffness_cycles):
            f0 = share * (1.0 + i / spec.stiffness_cycles)
            progress(f0, f"passive stiffness: slow sweep {i + 1} of {spec.stiffness_cycles}")
            # To the limits found: the resistance there is the threshold, so it may be exceeded a
            # little (by half) before the sweep gives up.
            up.append(run.slow(+1, low, high, resist_factor=STIFFNESS_RESIST_FACTOR))
            down.append(run.slow(-1, low, high, resist_factor=STIFFNESS_RESIST_FACTOR))
        curve = elastic_curve(up, down, spec.gravity)
        segments = stiffness_segments(curve, spec.segments)
        out["passive_stiffness"] = {
            "segments": [
                {
                    "from_rad": s.from_rad,
                    "to_rad": s.to_rad,
                    "stiffness_nm_per_rad": s.stiffness_nm_per_rad,
                    "r_squared": s.r_squared,
                }
                for s in segments
            ],
            "curve_angle_rad": curve.angle_rad.tolist(),
            "curve_resistance_nm": curve.resistance_nm.tolist(),
            "speed_rad_per_s": spec.slow_speed_rad_per_s,
        }
    if AssessmentKind.VELOCITY_RESISTANCE in steps:
        strokes: list[Move] = []
        targets: list[float] = []
        span = high - low
        for i, speed in enumerate(spec.speeds_rad_per_s):
            f0 = share * (2.0 + i / len(spec.speeds_rad_per_s))
            # The stroke brakes before the flexion limit: its speed is what the range allows.
            v = _reachable_speed(speed, span - 2 * STROKE_MARGIN_RAD, spec.acceleration_rad_per_s2)
            progress(f0, f"velocity resistance: stroke at {math.degrees(v):.0f} deg/s")
            brake_at = (
                high
                - STROKE_MARGIN_RAD
                - braking_distance_rad(v, spec.acceleration_rad_per_s2, STROKE_JERK_TIME_S)
            )
            strokes.append(
                move(
                    dut,
                    v,
                    run.bounded(+1, low, brake_at, resist=False),
                    acceleration_rad_per_s2=spec.acceleration_rad_per_s2,
                    jerk_time_s=STROKE_JERK_TIME_S,
                    timeout_s=3.0 + 4.0 * span / v,
                )
            )
            targets.append(speed)
            run.slow(-1, low, high, resist=False)
        fit = fit_velocity_resistance(strokes, curve, spec.gravity, dut.loop_rate_hz)
        figures = [
            stroke_figures(m, t, curve, spec.gravity, fit, dut.loop_rate_hz)
            for m, t in zip(strokes, targets, strict=True)
        ]
        grades = grade(fit, figures[-1], low, high)
        out["velocity_resistance"] = {
            "strokes": [
                {
                    "target_speed_rad_per_s": f.target_speed_rad_per_s,
                    "cruise_speed_rad_per_s": f.cruise_speed_rad_per_s,
                    "mean_resistance_nm": f.mean_resistance_nm,
                    "peak_resistance_nm": f.peak_resistance_nm,
                    "ended": f.ended,
                    "catch_angle_rad": f.catch_angle_rad,
                }
                for f in figures
            ],
            "resistance_growth_nm_s_per_rad": resistance_growth(figures),
            "threshold_rad_per_s": fit.threshold_rad_per_s,
            "reflex_gain_nm_s_per_rad": fit.gain_nm_s_per_rad,
            "damping_nm_s_per_rad": fit.damping_nm_s_per_rad,
            "inertia_kg_m2": fit.inertia_kg_m2,
            "fit_residual_rms_nm": fit.residual_rms_nm,
            "catch_angle_rad": figures[-1].catch_angle_rad,
            "scale": {
                "tardieu_x": grades.tardieu_x,
                "tardieu_r1_rad": grades.tardieu_r1_rad,
                "tardieu_r2_rad": grades.tardieu_r2_rad,
                "modified_ashworth_analogue": grades.ashworth,
                "reason": grades.reason,
                "limits": LIMITS,
            },
        }
    progress(0.97, "taking the knee to the middle of its range")
    mid = 0.5 * (low + high)
    here = dut.read().knee_angle_rad
    if here < mid:
        run.slow(+1, low, mid, resist=False)
    else:
        run.slow(-1, mid, high, resist=False)
    return out
