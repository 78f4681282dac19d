import { useLive } from "../live/LiveContext";
import { faultWords } from "../live/faultWords";
import { DRIVE_STATE_WORDS, SIM_PATIENT_LABELS } from "../util/format";

/** Drive state at a glance, in the shell: fault in red, enabled in green, otherwise neutral. */
export function DeviceBadge() {
  const { status, link, simPatient } = useLive();
  let kind = "neutral";
  let text = "No device";
  if (status.fault) {
    kind = "fault";
    // The cause and what to do are in the screen's stop banner; the header says it stopped.
    text = "Orthosis stopped";
  } else if (status.connected) {
    kind = status.enabled ? "enabled" : "neutral";
    text = `${status.device_kind === "real" ? "Orthosis" : "Simulated"} · ${DRIVE_STATE_WORDS[status.drive_state ?? ""] ?? "state unknown"}`;
  }
  // The simulated patient on the simulated orthosis (a real orthosis has a real patient).
  const patient = status.device_kind !== "real" && simPatient ? SIM_PATIENT_LABELS[simPatient] ?? simPatient : "";
  return (
    <a href="#/device" className={`badge badge-${kind}`} data-testid="device-badge" title={status.fault ? `${faultWords(status.fault, status.torque_limit_nm).cause}. Live link: ${link}` : `Live link: ${link}`}>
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
