"""From the recorded moves to the assessment's figures. Pure functions of arrays (no device).

Resistance is what the orthosis had to add to gravity to move the knee: R = tau_spring + g(q), with
g the shank's gravity torque (gravity.py), positive when it resists flexion. Quasi-static sweeps in
both directions, averaged at each angle, cancel the velocity-dependent part: what remains is the
elastic resistance, whose slope is the passive stiffness. The strokes' resistance beyond that is
fitted as inertia, viscosity and a stretch reflex that sets in above a velocity threshold.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.signal import savgol_filter

from controller.assess.gravity import LegGravity
from controller.assess.knee_motion import Move
from controller.errors import CalibrationError

Array = npt.NDArray[np.float64]

#: Angle bins of the elastic curve, rad (about 4.6 degrees: a swing of the shank on the spring,
#: about 0.45 s, at the slow sweep's 10 deg/s, so that its ringing averages out).
BIN_RAD = 0.08
#: A catch is detected where the velocity-dependent resistance exceeds the viscous and inertial
#: fit by this much (about 3x the torque estimate's noise on the real spring, CEP 2015 Fig. 19a).
CATCH_DETECT_NM = 0.5
CATCH_SAMPLES = 5


def gravity_torque(gravity: LegGravity, knee_rad: Array) -> Array:
    return gravity.moment_nm * np.sin(gravity.thigh_angle_rad - knee_rad)


def resistance_nm(move: Move, gravity: LegGravity) -> Array:
    return move.torque_nm + gravity_torque(gravity, move.knee_rad)


@dataclass(frozen=True, slots=True)
class ElasticCurve:
    """Elastic resistance against knee angle (averaged over both directions)."""

    angle_rad: Array
    resistance_nm: Array

    def at(self, knee_rad: Array) -> Array:
        return np.interp(knee_rad, self.angle_rad, self.resistance_nm)


def _cruise(move: Move, fraction: float = 0.98) -> npt.NDArray[np.bool_]:
    peak = move.peak_speed_rad_per_s
    return np.asarray(np.abs(move.commanded_rad_per_s) >= fraction * peak)


def _binned(knee: Array, value: Array, edges: Array) -> Array:
    idx = np.digitize(knee, edges) - 1
    out = np.full(edges.size - 1, np.nan)
    for i in range(edges.size - 1):
        sel = idx == i
        if np.count_nonzero(sel) >= 2:
            out[i] = float(np.mean(value[sel]))
    return out


def elastic_curve(up: list[Move], down: list[Move], gravity: LegGravity) -> ElasticCurve:
    """Mean of flexing and extending resistance at each angle bin both directions covered."""
    if not up or not down:
        raise CalibrationError("passive stiffness: sweeps in both directions are needed")

    def gather(moves: list[Move]) -> tuple[Array, Array]:
        knee = np.concatenate([m.knee_rad[_cruise(m)] for m in moves])
        res = np.concatenate([resistance_nm(m, gravity)[_cruise(m)] for m in moves])
        return knee, res

    q_up, r_up = gather(up)
    q_dn, r_dn = gather(down)
    low, high = max(q_up.min(), q_dn.min()), min(q_up.max(), q_dn.max())
    if high - low < 3 * BIN_RAD:
        raise CalibrationError(f"passive stiffness: the sweeps overlap over {high - low:.3f} rad only")
    edges = np.arange(low, high + BIN_RAD / 2, BIN_RAD)
    mean = 0.5 * (_binned(q_up, r_up, edges) + _binned(q_dn, r_dn, edges))
    centres = 0.5 * (edges[:-1] + edges[1:])
    keep = np.isfinite(mean)
    return ElasticCurve(centres[keep], mean[keep])


@dataclass(frozen=True, slots=True)
class StiffnessSegment:
    from_rad: float
    to_rad: float
    stiffness_nm_per_rad: float
    r_squared: float


def stiffness_segments(curve: ElasticCurve, segments: int) -> list[StiffnessSegment]:
    """Slope of the elastic resistance over equal parts of the range (extension to flexion); fewer
    parts than asked when the range holds fewer than three angle bins per part."""
    segments = max(1, min(segments, curve.angle_rad.size // 3))
    edges = np.linspace(curve.angle_rad[0], curve.angle_rad[-1], segments + 1)
    out: list[StiffnessSegment] = []
    for a, b in itertools.pairwise(edges):
        sel = (curve.angle_rad >= a - 1e-9) & (curve.angle_rad <= b + 1e-9)
        q, r = curve.angle_rad[sel], curve.resistance_nm[sel]
        if q.size < 3:
            raise CalibrationError(f"passive stiffness: too few angles in [{a:.2f}, {b:.2f}] rad")
        slope, intercept = np.polyfit(q, r, 1)
        resid = r - (slope * q + intercept)
        total = float(np.sum((r - r.mean()) ** 2))
        r2 = 1.0 - float(np.sum(resid**2)) / total if total > 0 else 0.0
        out.append(StiffnessSegment(float(a), float(b), float(slope), r2))
    return out


def catch_regressor(speed: Array, threshold: float) -> Array:
    """Stretch-reflex onset: zero below the threshold, (|v| - threshold)^2 / threshold above."""
    excess = np.maximum(np.abs(speed) - threshold, 0.0)
    return np.asarray(np.sign(speed) * excess * excess / threshold)


@dataclass(frozen=True, slots=True)
class VelocityFit:
    inertia_kg_m2: float
    damping_nm_s_per_rad: float
    threshold_rad_per_s: float | None  # None: no catch
    gain_nm_s_per_rad: float
    residual_rms_nm: float


@dataclass(frozen=True, slots=True)
class StrokeFigures:
    target_speed_rad_per_s: float
    cruise_speed_rad_per_s: float
    mean_resistance_nm: float  # velocity-dependent resistance over the cruise
    peak_resistance_nm: float  # beyond viscosity and inertia: the reflex's part
    ended: str
    catch_angle_rad: float | None


def _stroke_arrays(move: Move, curve: ElasticCurve, gravity: LegGravity, rate_hz: float) -> tuple[Array, ...]:
    window = max(5, int(0.05 * rate_hz) | 1)
    acc = savgol_filter(move.velocity_rad_per_s, window, 2, deriv=1, delta=1.0 / rate_hz)
    dyn = resistance_nm(move, gravity) - curve.at(move.knee_rad)
    moving = np.abs(move.commanded_rad_per_s) > 0.02
    return move.knee_rad[moving], move.velocity_rad_per_s[moving], acc[moving], dyn[moving]


def fit_velocity_resistance(
    strokes: list[Move], curve: ElasticCurve, gravity: LegGravity, rate_hz: float
) -> VelocityFit:
    """Least squares of R_dyn = I a + b v + gain catch(v; threshold), the threshold by grid search;
    no catch when the catch term does not explain 0.2 N m rms or more of the resistance."""
    parts = [_stroke_arrays(m, curve, gravity, rate_hz) for m in strokes]
    v = np.concatenate([p[1] for p in parts])
    acc = np.concatenate([p[2] for p in parts])
    dyn = np.concatenate([p[3] for p in parts])
    base = np.column_stack([acc, v])
    coef0, *_ = np.linalg.lstsq(base, dyn, rcond=None)
    sse0 = float(np.sum((dyn - base @ coef0) ** 2))
    best: tuple[float, float, npt.NDArray[np.float64]] | None = None
    top = float(np.max(np.abs(v)))
    for thr in np.arange(0.05, 0.95 * top, 0.01):
        a = np.column_stack([acc, v, catch_regressor(v, float(thr))])
        coef, *_ = np.linalg.lstsq(a, dyn, rcond=None)
        if coef[2] <= 0.0:
            continue
        sse = float(np.sum((dyn - a @ coef) ** 2))
        if best is None or sse < best[0]:
            best = (sse, float(thr), coef)
    n = max(1, dyn.size)
    if best is None or math.sqrt(max(sse0 - best[0], 0.0) / n) < 0.2:
        return VelocityFit(float(coef0[0]), float(coef0[1]), None, 0.0, math.sqrt(sse0 / n))
    sse, thr, coef = best
    return VelocityFit(float(coef[0]), float(coef[1]), thr, float(coef[2]), math.sqrt(sse / n))


def stroke_figures(
    move: Move, target: float, curve: ElasticCurve, gravity: LegGravity, fit: VelocityFit, rate_hz: float
) -> StrokeFigures:
    q, v, acc, dyn = _stroke_arrays(move, curve, gravity, rate_hz)
    cruise = (
        np.abs(move.commanded_rad_per_s[np.abs(move.commanded_rad_per_s) > 0.02])
        >= 0.98 * move.peak_speed_rad_per_s
    )
    excess = dyn - fit.inertia_kg_m2 * acc - fit.damping_nm_s_per_rad * v
    # Held for CATCH_SAMPLES ticks while the knee moves: not one noisy sample at the stroke's start.
    above = (excess > CATCH_DETECT_NM) & (np.abs(v) > 0.1)
    run = np.convolve(above.astype(float), np.ones(CATCH_SAMPLES), mode="valid")
    over = np.flatnonzero(run >= CATCH_SAMPLES)
    catch = float(q[over[0]]) if over.size and fit.threshold_rad_per_s is not None else None
    return StrokeFigures(
        target_speed_rad_per_s=target,
        cruise_speed_rad_per_s=float(np.mean(np.abs(v[cruise]))) if cruise.any() else 0.0,
        mean_resistance_nm=float(np.mean(dyn[cruise])) if cruise.any() else float("nan"),
        peak_resistance_nm=float(np.max(excess)),
        ended=move.ended.value,
        catch_angle_rad=catch,
    )


def resistance_growth(figures: list[StrokeFigures]) -> float:
    """Slope of the cruise resistance against the cruise speed, N m per rad/s."""
    v = np.array([f.cruise_speed_rad_per_s for f in figures])
    r = np.array([f.mean_resistance_nm for f in figures])
    keep = np.isfinite(r) & (v > 0)
    if np.count_nonzero(keep) < 2:
        raise CalibrationError("velocity resistance: fewer than two strokes reached a cruise")
    return float(np.polyfit(v[keep], r[keep], 1)[0])
