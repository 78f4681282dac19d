// Every number on screen carries its unit.
export function fmt(value: number | null | undefined, unit: string, digits = 1): string {
  if (value === null || value === undefined || !Number.isFinite(value)) return "—";
  // A value that rounds to zero reads 0, not -0.00.
  const shown = value.toFixed(digits).replace(/^-(0(\.0+)?)$/, "$1");
  // Degrees and percent sit on the number; other units get a (thin) space.
  return unit === "°" || unit === "%" ? `${shown}${unit}` : `${shown} ${unit}`;
}

export function fmtDate(unixS: number | null | undefined): string {
  if (unixS === null || unixS === undefined || !Number.isFinite(unixS)) return "—";
  return new Date(unixS * 1000).toLocaleString(undefined, { dateStyle: "medium", timeStyle: "short" });
}

export function fmtDuration(seconds: number | null | undefined): string {
  if (seconds === null || seconds === undefined || !Number.isFinite(seconds)) return "—";
  const m = Math.floor(seconds / 60);
  const s = Math.round(seconds % 60);
  return m > 0 ? `${m} min ${s} s` : `${s} s`;
}

export const MODE_LABELS: Record<string, string> = {
  transparent: "Transparent walking",
  torque_tracking: "Torque test",
  fixed_impedance: "Fixed impedance",
  variable_impedance: "Variable impedance (schedule)",
  position_hold: "Hold position",
};

export const CONTROLLER_LABELS: Record<string, string> = {
  hinf: "H-infinity",
  pi: "PI",
  dob: "Disturbance observer",
};

/** A session's state in a therapist's words (backend/session_models.py SessionState). A session
 * ends aborted by STOP (its recording complete) or, its recording cut short, by a lost controller
 * or a backend restart. */
export function sessionStateWords(s: { state: string; recording_complete?: boolean | null }): string {
  if (s.state === "aborted") return s.recording_complete === false ? "Ended early" : "Ended by STOP";
  return SESSION_STATE_LABELS[s.state] ?? "Unknown";
}

const SESSION_STATE_LABELS: Record<string, string> = {
  created: "Prepared",
  running: "Running",
  paused: "Paused",
  stopped: "Finished",
};

/** Who sets the pace of a variable-impedance session, in a therapist's words. */
export const GAIT_TIMING_LABELS: Record<string, { short: string; detail: string }> = {
  trajectory: { short: "The orthosis leads", detail: "reference timing" },
  online: { short: "The patient leads", detail: "estimated from the knee" },
};

/** The CiA 402 drive states in a word (the Device screen keeps the state's own name for the
 * engineer in a detail line). */
export const DRIVE_STATE_WORDS: Record<string, string> = {
  not_ready_to_switch_on: "starting",
  switch_on_disabled: "off",
  ready_to_switch_on: "ready",
  switched_on: "ready",
  operation_enabled: "enabled",
  quick_stop_active: "quick stop",
  fault_reaction_active: "fault",
  fault: "fault",
};

export const DEG_PER_RAD = 180 / Math.PI;

/** The simulated patient in a word or two, for the header (controller/modes.py PatientBehaviour). */
export const SIM_PATIENT_LABELS: Record<string, string> = {
  held: "leg held",
  compliant: "relaxed leg",
  resisting: "resisting",
  walker: "walking",
  spastic: "spastic",
  fatiguing: "tiring walker",
};

/** Session time as the clock on the wall reads it: 0:07, 12:45. */
export function mmss(seconds: number): string {
  if (!Number.isFinite(seconds)) return "";
  const sign = seconds < 0 ? "−" : "";
  const s = Math.floor(Math.abs(seconds));
  return `${sign}${Math.floor(s / 60)}:${String(s % 60).padStart(2, "0")}`;
}
