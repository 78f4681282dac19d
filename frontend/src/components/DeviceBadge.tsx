import { useLive } from "../live/LiveContext";
import { SIM_PATIENT_LABELS } from "../util/format";

/** The CiA 402 drive states in a word (the device screen shows the state's own name). */
const DRIVE_WORDS: Record<string, string> = {
  not_ready_to_switch_on: "starting",
  switch_on_disabled: "off",
  ready_to_switch_on: "ready",
  switched_on: "ready",
  operation_enabled: "enabled",
  quick_stop_active: "quick stop",
  fault_reaction_active: "fault",
  fault: "fault",
};

/** Drive state at a glance, in the shell: fault in red, enabled in green, otherwise neutral. */
export function DeviceBadge() {
  const { status, link, simPatient } = useLive();
  let kind = "neutral";
  let text = "No device";
  if (status.fault) {
    kind = "fault";
    text = `Fault: ${status.fault}`;
  } else if (status.connected) {
    kind = status.enabled ? "enabled" : "neutral";
    text = `${status.device_kind === "real" ? "Orthosis" : "Simulated"} · ${DRIVE_WORDS[status.drive_state ?? ""] ?? (status.drive_state || "unknown")}`;
  }
  // The simulated patient on the simulated orthosis (a real orthosis has a real patient).
  const patient = status.device_kind !== "real" && simPatient ? SIM_PATIENT_LABELS[simPatient] ?? simPatient : "";
  return (
    <a href="#/device" className={`badge badge-${kind}`} data-testid="device-badge" title={`Live link: ${link}`}>
      <span className={`dot dot-${link}`} aria-hidden="true" />
      {text}
      {patient ? (
        <span className="badge-patient" data-testid="sim-patient">
          {" "}
          · patient: {patient}
        </span>
      ) : null}
    </a>
  );
}
