"""A stiffness schedule proposed from a knee assessment, each value with the rule that produced it.

The layout is the CEP 2015 two-phase schedule (stance 0-60 %, swing 60-100 % of the gait cycle,
Perry 1992) on the normal-gait trajectory, and the rules start from its values (stance 100, swing
25 N m/rad, no damping, CEP 2015 sec. 5.2):
- swing stiffness: 25 N m/rad plus the patient's mean passive stiffness, so the virtual spring
  still brings the knee to the trajectory's flexion against the tissue's own spring; at most
  60 N m/rad, the highest stiffness whose control bandwidth CEP 2015 Table 5 characterises;
- a range cap on each phase: where the trajectory goes beyond an end of the range of motion that
  the patient's resistance set (not the orthosis' torque or the allowed range) by d,
  a spring k pushes k d into the limit, so k is capped at the range-of-motion threshold / d (the
  resistance at which the assessment stopped the knee);
- swing damping: with a catch, the reflex gain (N m s/rad), at most 15 N m s/rad, so the
  impedance law resists the velocity error where the stretch reflex adds its own; none without;
- stance damping: none, as in CEP 2015;
- a torque cap on each phase, last: the patient's torque limit over the largest distance the
  phase's reference can be from a walking knee (backend/schedule_torque.py, the session form's own
  check), so that the proposal's springs ask no more than the patient's limit (the swing damping
  adds to it while the knee moves faster than its reference; the form's check judges springs only).
The therapist reviews and edits every value before it is saved as a schedule version.
"""

from __future__ import annotations

import math
from typing import Any

from pydantic import BaseModel

from backend.schedule_torque import expected_peak
from backend.schedules import DAMPING_MAX_NM_S_PER_RAD, Phase
from controller.control.gait_reference import GaitReference

STANCE_END_PERCENT = 60.0
CEP_STANCE_NM_PER_RAD = 100.0
CEP_SWING_NM_PER_RAD = 25.0
#: CEP 2015 Table 5 characterises stiffness control up to 60 N m/rad.
SWING_MAX_NM_PER_RAD = 60.0


class ProposedValue(BaseModel):
    value: float
    rule: str


class ProposedPhase(BaseModel):
    start_percent: float
    end_percent: float
    stiffness: ProposedValue
    damping: ProposedValue


class ProposedSchedule(BaseModel):
    assessment_id: int
    phases: list[ProposedPhase]
    #: The same phases as a schedule to save (POST /api/patients/{id}/schedules or .../versions).
    schedule: list[Phase]


def _trajectory_range(reference: GaitReference, start: float, end: float) -> tuple[float, float]:
    angles = [reference.angle_rad(start / 100.0 + (end - start) / 100.0 * i / 200.0) for i in range(201)]
    return min(angles), max(angles)


def _range_cap(k: float, rule: str, lo: float, hi: float, rom: dict[str, Any]) -> tuple[float, str]:
    ext, flex, threshold = (
        rom["extension_limit_rad"],
        rom["flexion_limit_rad"],
        rom["resistance_threshold_nm"],
    )
    # Only an end the patient's resistance set is the patient's: one the orthosis' torque or the
    # allowed range ended (a seated shank's gravity at extension, say) says nothing of the knee.
    beyond_flex = hi - flex if rom["flexion_limited_by"] == "resistance" else 0.0
    beyond_ext = ext - lo if rom["extension_limited_by"] == "resistance" else 0.0
    beyond = max(beyond_flex, beyond_ext, 0.0)
    if beyond <= 0.0:
        return k, rule + "; no end of the measured range that the knee's resistance set is in the way"
    cap = threshold / beyond
    if cap >= k:
        return k, rule + f"; {math.degrees(beyond):.0f} deg beyond the range, below its cap {cap:.0f}"
    return cap, (
        f"capped at {cap:.1f} N m/rad: the trajectory goes {math.degrees(beyond):.0f} deg beyond the "
        f"measured range ({math.degrees(ext):.0f}-{math.degrees(flex):.0f} deg), where "
        f"{threshold:.0f} N m stopped the knee (uncapped: {rule})"
    )


def _torque_cap(
    k: float, rule: str, start: float, end: float, torque_limit_nm: float, reference: GaitReference
) -> tuple[float, str]:
    unit = Phase(start_percent=start, end_percent=end, stiffness_nm_per_rad=1.0, damping_nm_s_per_rad=0.0)
    _, _, deviation = expected_peak([unit], reference)
    # Rounded down to the 0.1 the proposal shows, so that the value shown still holds.
    cap = math.floor(10.0 * torque_limit_nm / deviation) / 10.0 if deviation > 0.0 else k
    if cap >= k:
        return k, rule
    return cap, (
        f"capped at {cap:.1f} N m/rad: the patient's {torque_limit_nm:g} N m torque limit over the "
        f"{math.degrees(deviation):.0f} deg this phase's reference can be from a walking knee "
        f"(uncapped: {k:.1f} N m/rad, {rule})"
    )


def propose(
    assessment_id: int,
    result: dict[str, Any],
    torque_limit_nm: float,
    reference: GaitReference | None = None,
) -> ProposedSchedule:
    """The proposal for a succeeded assessment's result (passive stiffness at least), for a patient
    whose torque limit is `torque_limit_nm`."""
    reference = reference or GaitReference()
    rom = result["range_of_motion"]
    segments = result.get("passive_stiffness", {}).get("segments", [])
    passive = sum(s["stiffness_nm_per_rad"] for s in segments) / len(segments) if segments else None
    velocity = result.get("velocity_resistance")

    stance_k, stance_rule = CEP_STANCE_NM_PER_RAD, "CEP 2015 stance stiffness"
    stance_k, stance_rule = _range_cap(stance_k, stance_rule, *_trajectory_range(reference, 0.0, 60.0), rom)
    if passive is None:
        swing_k, swing_rule = CEP_SWING_NM_PER_RAD, "CEP 2015 swing stiffness (no passive stiffness measured)"
    else:
        raw = CEP_SWING_NM_PER_RAD + max(passive, 0.0)
        swing_k = min(raw, SWING_MAX_NM_PER_RAD)
        swing_rule = f"CEP 2015 swing 25 N m/rad + passive stiffness {passive:.1f} N m/rad"
        if raw > SWING_MAX_NM_PER_RAD:
            swing_rule += f" = {raw:.0f}, held at 60 (CEP 2015 Table 5's highest)"
    swing_k, swing_rule = _range_cap(swing_k, swing_rule, *_trajectory_range(reference, 60.0, 100.0), rom)
    limit = torque_limit_nm
    stance_k, stance_rule = _torque_cap(stance_k, stance_rule, 0.0, STANCE_END_PERCENT, limit, reference)
    swing_k, swing_rule = _torque_cap(swing_k, swing_rule, STANCE_END_PERCENT, 100.0, limit, reference)
    if velocity is not None and velocity.get("threshold_rad_per_s") is not None:
        gain = float(velocity["reflex_gain_nm_s_per_rad"])
        swing_b = min(gain, DAMPING_MAX_NM_S_PER_RAD)
        threshold_deg = math.degrees(velocity["threshold_rad_per_s"])
        swing_b_rule = f"reflex gain {gain:.2f} N m s/rad (catch above {threshold_deg:.0f} deg/s)"
    elif velocity is not None:
        swing_b, swing_b_rule = 0.0, "no catch found: no damping (CEP 2015)"
    else:
        swing_b, swing_b_rule = 0.0, "velocity resistance not assessed: no damping (CEP 2015)"
    phases = [
        ProposedPhase(
            start_percent=0.0,
            end_percent=STANCE_END_PERCENT,
            stiffness=ProposedValue(value=round(stance_k, 1), rule=stance_rule),
            damping=ProposedValue(value=0.0, rule="CEP 2015 stance: no damping"),
        ),
        ProposedPhase(
            start_percent=STANCE_END_PERCENT,
            end_percent=100.0,
            stiffness=ProposedValue(value=round(swing_k, 1), rule=swing_rule),
            damping=ProposedValue(value=round(swing_b, 2), rule=swing_b_rule),
        ),
    ]
    schedule = [
        Phase(
            start_percent=p.start_percent,
            end_percent=p.end_percent,
            stiffness_nm_per_rad=p.stiffness.value,
            damping_nm_s_per_rad=p.damping.value,
        )
        for p in phases
    ]
    return ProposedSchedule(assessment_id=assessment_id, phases=phases, schedule=schedule)
