// The seven gait phases (Perry 1992), as in controller/modes.py; the first four are stance.
export const GAIT_PHASES = [
  "loading_response",
  "mid_stance",
  "terminal_stance",
  "pre_swing",
  "initial_swing",
  "mid_swing",
  "terminal_swing",
] as const;
export type GaitPhase = (typeof GAIT_PHASES)[number];

export const PHASE_LABELS: Record<GaitPhase, string> = {
  loading_response: "Loading response",
  mid_stance: "Mid stance",
  terminal_stance: "Terminal stance",
  pre_swing: "Pre-swing",
  initial_swing: "Initial swing",
  mid_swing: "Mid swing",
  terminal_swing: "Terminal swing",
};

export function phaseIndex(phase: string): number {
  const i = (GAIT_PHASES as readonly string[]).indexOf(phase);
  return i; // -1 outside walking
}

export function phaseLabel(phase: string): string {
  return (PHASE_LABELS as Record<string, string>)[phase] ?? "Not walking";
}
