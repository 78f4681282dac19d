// Faults in a therapist's words: what happened and what to do next. The controller's code and
// reason stay available for the engineer in a detail line (controller/safety/faults.py FaultCode).

export interface FaultWords {
  /** What happened, in plain words. */
  cause: string;
  /** What to do before Reset. */
  next: string;
}

/** The measured-torque trip for a torque limit: limit + max(1 N·m, 20 %) (docs/safety.md). */
export function torqueTripNm(limitNm: number): number {
  return limitNm + Math.max(1, 0.2 * limitNm);
}

const n = (v: number) => (Number.isInteger(v) ? String(v) : v.toFixed(1));

export function faultWords(code: string, torqueLimitNm?: number | null): FaultWords {
  const trip = torqueLimitNm ? `${n(torqueTripNm(torqueLimitNm))} N·m` : "the torque limit";
  const still = "ask the patient to stand still, then Reset";
  const table: Record<string, FaultWords> = {
    torque_limit: { cause: `Knee torque passed ${trip}`, next: still },
    knee_out_of_patient_range: { cause: "The knee left the range set for this patient", next: "bring the knee back into range, then Reset" },
    knee_out_of_device_range: { cause: "The knee angle reading is outside what the orthosis can reach", next: "check the knee angle sensor before you Reset" },
    knee_velocity_limit: { cause: "The knee moved faster than allowed", next: still },
    deflection_implausible: { cause: "The spring is bent further than it can be", next: "check the spring and its sensor before you Reset" },
    spring_torque_mismatch: { cause: "The spring and the motor disagree about the torque", next: "check the spring before you Reset" },
    motor_encoder_frozen: { cause: "The motor position sensor stopped changing", next: "call the engineer; Reset only once it is checked" },
    output_encoder_frozen: { cause: "The knee angle sensor stopped changing", next: "call the engineer; Reset only once it is checked" },
    motor_encoder_jump: { cause: "The motor position sensor jumped", next: "call the engineer; Reset only once it is checked" },
    output_encoder_jump: { cause: "The knee angle sensor jumped", next: "call the engineer; Reset only once it is checked" },
    loop_overrun: { cause: "The controller fell behind its timing", next: "close other programs on the controller computer, then Reset" },
    feedback_stale: { cause: "The drive's answers arrived late", next: "check the drive cable, then Reset" },
    drive_heartbeat_lost: { cause: "The drive stopped answering", next: "check the drive's power and cable, then Reset" },
    drive_emcy: { cause: "The drive reported a fault of its own", next: "check the drive (see the detail below), then Reset" },
    drive_not_verified: { cause: "The drive's settings could not be confirmed", next: "reconnect the device, then Reset" },
    calibration_lost: { cause: "The spring calibration is no longer loaded", next: "calibrate on the Device screen, then Reset" },
    console_lost: { cause: "This console stopped answering the orthosis", next: "keep this page open and in front; Reset when ready" },
    backend_lost: { cause: "The recording server stopped answering the orthosis", next: "wait until the header shows the device again, then Reset" },
    non_finite: { cause: "The controller computed an invalid value", next: "call the engineer; Reset only once it is checked" },
    emergency_stop: { cause: "STOP was pressed", next: "when the patient is safe, Reset" },
  };
  return table[code] ?? { cause: "The orthosis stopped itself for safety", next: "check the patient and the device, then Reset" };
}

/** What the newest second of telemetry says about a reset now: a torque or speed trip whose cause
 * is still there latches again at once, so the console explains that before Reset. */
export interface RelatchRisk {
  torqueNowNm: number;
  kneeRangeDeg: number;
  /** A sentence for the therapist, or "" when nothing suggests the stop would latch again. */
  warning: string;
}

export const RELATCH_TORQUE_FRACTION = 0.8;
/** Stops caused by the patient's load or motion, which the same motion causes again. */
const LOAD_FAULTS = new Set(["torque_limit", "knee_velocity_limit", "spring_torque_mismatch"]);
/** More knee motion than this in the last second: the patient is still moving. */
export const RELATCH_MOTION_DEG = 5;

export function relatchRisk(
  code: string,
  limitNm: number | null | undefined,
  window: { torqueNm: readonly number[]; kneeDeg: readonly number[] },
): RelatchRisk {
  const finite = (xs: readonly number[]) => xs.filter((x) => Number.isFinite(x));
  const torques = finite(window.torqueNm).map(Math.abs);
  const knees = finite(window.kneeDeg);
  const torqueNowNm = torques.length ? Math.max(...torques) : 0;
  const kneeRangeDeg = knees.length ? Math.max(...knees) - Math.min(...knees) : 0;
  let warning = "";
  const trip = limitNm ? torqueTripNm(limitNm) : null;
  // Whatever stopped it: a stopped orthosis loaded near the trip trips again once reset.
  if (trip !== null && torqueNowNm > RELATCH_TORQUE_FRACTION * trip) {
    warning = `The knee torque is still ${torqueNowNm.toFixed(1)} N·m, close to the ${n(trip)} N·m trip: a reset now would stop the orthosis again at once. Ask the patient to stand still and relax the leg first.`;
  } else if (LOAD_FAULTS.has(code) && kneeRangeDeg > RELATCH_MOTION_DEG) {
    warning = `The knee is still moving (${kneeRangeDeg.toFixed(0)}° in the last second): the stopped orthosis holds against it and a reset would trip again. Ask the patient to stand still first.`;
  }
  return { torqueNowNm, kneeRangeDeg, warning };
}
