"""The knee view's geometry and pose: what a telemetry sample draws as, without a viser server.

Sagittal plane (x forward, z up, knee axis along y). Knee angle 0 is full extension, flexion
positive swings the shank backwards; positive torque flexes the knee. The torque arc's span grows
with |tau| up to the 15 N m assist requirement of CEP 2015 (sec. 2), blue flexing, amber extending.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from controller.contract.enums import GaitPhase

#: Segment lengths of a 50th-percentile adult (metres); only the look depends on them.
THIGH_LENGTH_M = 0.42
SHANK_LENGTH_M = 0.43
HIP_HEIGHT_M = 0.92
#: Torque at which the arc is drawn at its full span: the assist requirement of CEP 2015.
FULL_SCALE_TORQUE_NM = 15.0
FULL_SCALE_ARC_RAD = math.radians(240.0)
ARC_RADIUS_M = 0.11
ARC_SEGMENTS = 32

#: Actuator housing sits on the lateral side of the knee.
LATERAL_OFFSET_M = 0.085

RGB = tuple[int, int, int]

FLEXION_COLOUR: RGB = (37, 99, 235)
EXTENSION_COLOUR: RGB = (217, 119, 6)
NO_PHASE_COLOUR: RGB = (148, 163, 184)
#: Stance phases in teals, swing phases in violets: a clinician reads stance/swing at a glance.
PHASE_COLOURS: dict[GaitPhase, RGB] = {
    GaitPhase.LOADING_RESPONSE: (13, 148, 136),
    GaitPhase.MID_STANCE: (15, 118, 110),
    GaitPhase.TERMINAL_STANCE: (17, 94, 89),
    GaitPhase.PRE_SWING: (20, 184, 166),
    GaitPhase.INITIAL_SWING: (139, 92, 246),
    GaitPhase.MID_SWING: (109, 40, 217),
    GaitPhase.TERMINAL_SWING: (91, 33, 182),
}


class KneeSample(Protocol):
    """What the scene reads from a telemetry sample (`controller.link.messages.TelemetrySample` fits)."""

    @property
    def t_s(self) -> float: ...
    @property
    def knee_angle_rad(self) -> float: ...
    @property
    def reference_angle_rad(self) -> float: ...
    @property
    def measured_torque_nm(self) -> float: ...
    @property
    def gait_phase(self) -> str: ...


@dataclass(frozen=True, slots=True)
class ScenePose:
    """What the render thread last applied (read by tests and by the replay slider)."""

    t_s: float
    knee_angle_rad: float
    reference_angle_rad: float
    torque_nm: float
    phase_colour: RGB
    gait_phase: str = ""
    seq: int | None = None


@dataclass(frozen=True, slots=True)
class ReplaySample:
    """The few channels a replay needs, kept per decimated sample (a TelemetrySample is ~10x larger)."""

    seq: int
    t_s: float
    knee_angle_rad: float
    reference_angle_rad: float
    measured_torque_nm: float
    gait_phase: str


def pose_of(sample: KneeSample) -> ScenePose:
    """The pose the scene draws for `sample`: non-finite channels fall back to neutral values."""
    angle = _finite_or(sample.knee_angle_rad, 0.0)
    seq = getattr(sample, "seq", None)
    return ScenePose(
        t_s=float(sample.t_s),
        knee_angle_rad=angle,
        reference_angle_rad=_finite_or(sample.reference_angle_rad, angle),
        torque_nm=_finite_or(sample.measured_torque_nm, 0.0),
        phase_colour=phase_colour(sample.gait_phase),
        gait_phase=str(sample.gait_phase),
        seq=int(seq) if isinstance(seq, int) else None,
    )


# Wraps within the narrow panel of the console's view (viser's small bottom sheet), never clipped.
_READOUT_STYLE = (
    "font: 600 13px system-ui, sans-serif; line-height: 1.35; white-space: normal;"
    " overflow-wrap: anywhere; padding-bottom: 2px"
)
#: The id of the viewer's own software-WebGL notice (viser client, BrowserWarning.tsx).
VIEWER_SOFTWARE_TOAST = "webgl-software-rendering"


def readout_html(pose: ScenePose, applied_unix_s: float | None = None) -> str:
    """The panel's read-out: what the view shows, in words with units and as data attributes."""
    knee_deg = math.degrees(pose.knee_angle_rad)
    phase = pose.gait_phase.replace("_", " ") if pose.gait_phase else "no phase"
    seq = "" if pose.seq is None else f' data-seq="{pose.seq}"'
    applied = "" if applied_unix_s is None else f' data-applied-unix-s="{applied_unix_s:.6f}"'
    return (
        f'<div class="genu-knee-readout"{seq}{applied} data-t-s="{pose.t_s:.4f}"'
        f' data-knee-angle-deg="{knee_deg:.3f}" data-torque-nm="{pose.torque_nm:.3f}"'
        f' style="{_READOUT_STYLE}">'
        f"Knee {knee_deg:.1f}° · torque {pose.torque_nm:+.1f} N·m · {phase}</div>"
    )


def rotation_about_knee_axis(angle_rad: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) of a rotation about +y: positive flexion moves the foot to -x."""
    half = 0.5 * angle_rad
    return (math.cos(half), 0.0, math.sin(half), 0.0)


def phase_colour(gait_phase: str) -> RGB:
    try:
        return PHASE_COLOURS[GaitPhase(gait_phase)]
    except ValueError:
        return NO_PHASE_COLOUR


def torque_arc_points(knee_angle_rad: float, torque_nm: float) -> npt.NDArray[np.float32]:
    """Line segments (ARC_SEGMENTS, 2, 3) of the torque arc in the knee frame.

    The arc starts at the shank and turns the way the torque pushes it; its span is proportional to
    |torque| and saturates at FULL_SCALE_TORQUE_NM. Zero torque gives a degenerate (invisible) arc.
    """
    if not math.isfinite(torque_nm):
        torque_nm = 0.0
    fraction = max(-1.0, min(1.0, torque_nm / FULL_SCALE_TORQUE_NM))
    start = knee_angle_rad
    angles = start + np.linspace(0.0, fraction * FULL_SCALE_ARC_RAD, ARC_SEGMENTS + 1)
    # Shank direction for angle a is (-sin a, 0, -cos a) (rotation of -z about +y).
    xs = -ARC_RADIUS_M * np.sin(angles)
    zs = -ARC_RADIUS_M * np.cos(angles)
    ys = np.full_like(xs, LATERAL_OFFSET_M + 0.03)
    pts = np.stack([xs, ys, zs], axis=-1).astype(np.float32)
    return np.stack([pts[:-1], pts[1:]], axis=1)


def _finite_or(value: float, default: float) -> float:
    v = float(value)
    return v if math.isfinite(v) else default
