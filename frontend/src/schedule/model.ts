// The stiffness schedule: phases over the gait cycle (0–100 %), each with a stiffness k_v and
// damping b_v of the impedance law tau = k_v (theta_d − theta) + b_v (dtheta_d − dtheta)
// (CEP 2015 sec. 4.4). The server validates again; these checks only give early feedback.
import openapi from "../../openapi.json";
import type { Phase } from "../api/types";

const P = openapi.components.schemas.Phase.properties;
const eq = P.equilibrium_angle_deg.anyOf[0] as { minimum: number; maximum: number };

/** Editing limits, read from the server's schema so the editor and the server always agree
 * (CEP 2015 used 20–100 N·m/rad stiffness and damping up to 15 N·m·s/rad). */
export const LIMITS = {
  stiffness_nm_per_rad: { min: P.stiffness_nm_per_rad.minimum, max: P.stiffness_nm_per_rad.maximum },
  damping_nm_s_per_rad: { min: P.damping_nm_s_per_rad.minimum, max: P.damping_nm_s_per_rad.maximum },
  equilibrium_angle_deg: { min: eq.minimum, max: eq.maximum },
  transition_s: { min: P.transition_s.minimum, max: P.transition_s.maximum },
} as const;

export const DEFAULT_TRANSITION_S = P.transition_s.default;

export function newPhase(start: number, end: number): Phase {
  return {
    start_percent: start,
    end_percent: end,
    stiffness_nm_per_rad: 25,
    damping_nm_s_per_rad: 0,
    reference: "trajectory",
    equilibrium_angle_deg: null,
    transition_s: DEFAULT_TRANSITION_S,
  };
}

/** CEP 2015 sec. 5.2: stance K1 = 100 N·m/rad, swing K2 = 25 N·m/rad, b_v = 0 (stance to 60 %). */
export function paperVariableImpedance(): Phase[] {
  return [
    { ...newPhase(0, 60), stiffness_nm_per_rad: 100 },
    { ...newPhase(60, 100), stiffness_nm_per_rad: 25 },
  ];
}

function inRange(v: number, lim: { min: number; max: number }): boolean {
  return Number.isFinite(v) && v >= lim.min && v <= lim.max;
}

/** Field errors keyed like the server's 422 locations: "phases.2.stiffness_nm_per_rad". */
export function validatePhases(phases: Phase[]): Record<string, string> {
  const errs: Record<string, string> = {};
  if (phases.length === 0) {
    errs.phases = "Add at least one phase.";
    return errs;
  }
  phases.forEach((p, i) => {
    const k = (f: string) => `phases.${i}.${f}`;
    const prevEnd = i === 0 ? 0 : phases[i - 1]!.end_percent;
    if (!Number.isFinite(p.start_percent) || p.start_percent !== prevEnd) {
      errs[k("start_percent")] = i === 0 ? "The first phase must start at 0 %." : `Must start where the previous phase ends (${prevEnd} %).`;
    }
    if (!Number.isFinite(p.end_percent) || p.end_percent <= p.start_percent) errs[k("end_percent")] = "Must be after the start.";
    if (i === phases.length - 1 && p.end_percent !== 100) errs[k("end_percent")] = "The last phase must end at 100 %.";
    for (const f of ["stiffness_nm_per_rad", "damping_nm_s_per_rad", "transition_s"] as const) {
      const lim = LIMITS[f];
      if (!inRange(p[f] ?? DEFAULT_TRANSITION_S, lim)) errs[k(f)] = `Must be between ${lim.min} and ${lim.max}.`;
    }
    if (p.reference === "equilibrium") {
      const lim = LIMITS.equilibrium_angle_deg;
      if (p.equilibrium_angle_deg === null || p.equilibrium_angle_deg === undefined || !inRange(p.equilibrium_angle_deg, lim)) {
        errs[k("equilibrium_angle_deg")] = `Needed for a fixed equilibrium: ${lim.min} to ${lim.max} °.`;
      }
    }
  });
  return errs;
}

export function clamp(v: number, lim: { min: number; max: number }): number {
  return Math.min(lim.max, Math.max(lim.min, v));
}

/** Set stiffness or damping of phase `i` (clamped to the limits, rounded to 0.5). */
export function setGain(phases: Phase[], i: number, field: "stiffness_nm_per_rad" | "damping_nm_s_per_rad", value: number): Phase[] {
  const v = Math.round(clamp(value, LIMITS[field]) * 2) / 2;
  return phases.map((p, j) => (j === i ? { ...p, [field]: v } : p));
}

/** Move the boundary between phase i and i+1 to `percent` (whole %, each phase ≥ 1 % long). */
export function moveBoundary(phases: Phase[], i: number, percent: number): Phase[] {
  if (i < 0 || i >= phases.length - 1) return phases;
  const lo = phases[i]!.start_percent + 1;
  const hi = phases[i + 1]!.end_percent - 1;
  const b = Math.round(clamp(percent, { min: lo, max: hi }));
  return phases.map((p, j) => (j === i ? { ...p, end_percent: b } : j === i + 1 ? { ...p, start_percent: b } : p));
}

/** Split phase i in two halves (for "add phase"). */
export function splitPhase(phases: Phase[], i: number): Phase[] {
  const p = phases[i];
  if (!p || p.end_percent - p.start_percent < 2) return phases;
  const mid = Math.round((p.start_percent + p.end_percent) / 2);
  return [...phases.slice(0, i), { ...p, end_percent: mid }, { ...p, start_percent: mid }, ...phases.slice(i + 1)];
}

/** Remove phase i; its neighbour takes over its span. */
export function removePhase(phases: Phase[], i: number): Phase[] {
  if (phases.length <= 1) return phases;
  const out = phases.filter((_, j) => j !== i);
  if (i === 0) out[0] = { ...out[0]!, start_percent: 0 };
  else out[i - 1] = { ...out[i - 1]!, end_percent: phases[i]!.end_percent };
  return out;
}

/** Type a phase's end: the next phase starts there too, so the cycle stays without gaps. A value
 * still being typed (empty, not a number) changes only the field itself. */
export function setEnd(phases: Phase[], i: number, percent: number): Phase[] {
  const moves = Number.isFinite(percent);
  return phases.map((p, j) => (j === i ? { ...p, end_percent: percent } : moves && j === i + 1 ? { ...p, start_percent: percent } : p));
}

/** Type a phase's start: the previous phase ends there too. */
export function setStart(phases: Phase[], i: number, percent: number): Phase[] {
  const moves = Number.isFinite(percent);
  return phases.map((p, j) => (j === i ? { ...p, start_percent: percent } : moves && j === i - 1 ? { ...p, end_percent: percent } : p));
}

/** Whether the phases differ from those last loaded or saved (edits that leaving would lose). */
export function samePhases(a: readonly Phase[], b: readonly Phase[]): boolean {
  return JSON.stringify(a) === JSON.stringify(b);
}
