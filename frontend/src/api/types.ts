// Names of the generated schema types used by the console, in one place so a regenerated schema
// only needs this file adjusted. Every type here comes from the backend's OpenAPI schema
// (`npm run gen:api` writes schema.d.ts); none is written by hand.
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
export type GaitTiming = S["GaitTiming"];
export type DeviceKind = S["DeviceKind"];
export type PatientBehaviour = S["PatientBehaviour"];
export type SimFault = S["SimFault"];

export type DeviceStatus = S["DeviceStatus"];
// Partial: the device screen merges a calibrate or confirm reply (calibration only) into its state.
export type CalibrationOut = Partial<S["CalibrationOut"]>;
export type Metrics = S["SessionMetrics"];
export type ChartSample = S["ChartSample"];
export type SamplesOut = S["SamplesOut"];
export type SessionProgress = S["SessionProgress"];
export type AssessmentProgress = S["AssessmentProgress"];
export type PhaseSupport = S["PhaseSupport"];
export type ProgressOut = S["ProgressOut"];
export type SimStatus = S["SimStatusOut"];
export type CommandOut = S["CommandOut"];
export type AuditRecord = S["AuditRecordOut"];
export type AuditVerify = S["AuditVerifyOut"];
export type CharacterizationTest = S["CharacterizationTest"];
export type CharacterizationStatus = S["CharacterizationStatus"];
export type CharacterizationResult = S["CharacterizationResult"];
export type TestIn = S["TestIn"];
