// Names of the generated schema types used by the console, in one place so a regenerated schema
// only needs this file adjusted.
import type { components } from "./schema";

type S = components["schemas"];
export type User = S["UserOut"];
export type Role = S["Role"];
export type Account = S["AccountOut"];
export type Patient = S["PatientOut"];
export type PatientIn = S["PatientIn"];
export type Phase = S["Phase"];
export type Schedule = S["ScheduleOut"];
export type ScheduleVersion = S["VersionOut"];
export type ScheduleTemplate = S["Template"];
export type Session = S["SessionOut"];
export type SessionEvent = S["EventOut"];
export type ControlMode = S["ControlMode"];
export type TorqueController = S["TorqueControllerKind"];
export type DeviceKind = S["DeviceKind"];
export type PatientBehaviour = S["PatientBehaviour"];
export type SimFault = S["SimFault"];

// The endpoints below answer with an untyped JSON object in the schema (no response model yet),
// so their shape is written here from the backend's handlers (backend/device.py, sessions.py,
// metrics.py) and read defensively: every field may be missing.

/** GET /api/device/status and the live socket's {type: "status"} messages. */
export interface DeviceStatus {
  connected: boolean;
  device_kind: DeviceKind | null;
  drive_state: string;
  mode: string;
  fault: string;
  fault_reason: string;
  enabled: boolean;
  calibrated: boolean;
  controller_alive: boolean;
  loop_rate_hz: number;
}

/** GET /api/device/calibration */
export interface CalibrationOut {
  calibrated?: boolean;
  calibration?: Record<string, unknown>;
}

/** GET /api/sessions/{id}/metrics (backend/metrics.py). */
export interface Metrics {
  sample_count?: number;
  duration_s?: number;
  gait_cycles?: number;
  cadence_steps_per_min?: number;
  knee_min_deg?: number | null;
  knee_max_deg?: number | null;
  knee_rom_deg?: number;
  rms_torque_error_nm?: number | null;
  assistance_work_positive_j?: number;
  assistance_work_net_j?: number;
  mean_stiffness_nm_per_rad?: number | null;
  loop_period_mean_us?: number | null;
  loop_jitter_us?: number | null;
  loop_period_max_us?: number | null;
  overruns?: number;
}

/** One sample as charts take it (angles in degrees); live socket and GET .../samples. */
export interface ChartSample {
  seq: number;
  t_s: number;
  knee_angle_deg: number;
  reference_angle_deg: number;
  desired_torque_nm: number;
  measured_torque_nm: number;
  gait_phase: string;
  gait_progress: number;
  stiffness_nm_per_rad: number;
  damping_nm_s_per_rad: number;
  drive_state: string;
  fault: string;
}

export interface SamplesOut {
  stride?: number;
  samples?: ChartSample[];
}

/** GET /api/patients/{id}/progress */
export interface ProgressPoint {
  session_id: number;
  started_at_unix_s: number | null;
  mode: string;
  knee_rom_deg: number | null;
  mean_stiffness_nm_per_rad: number | null;
  rms_torque_error_nm: number | null;
  duration_s: number | null;
  gait_cycles: number | null;
}
export interface ProgressOut {
  patient_id?: number;
  sessions?: ProgressPoint[];
}
