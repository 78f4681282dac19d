import { useLive } from "../live/LiveContext";

/** Drive state at a glance, in the shell: fault in red, enabled in green, otherwise neutral. */
export function DeviceBadge() {
  const { status, link } = useLive();
  let kind = "neutral";
  let text = "No device";
  if (status.fault) {
    kind = "fault";
    text = `Fault: ${status.fault}`;
  } else if (status.connected) {
    kind = status.enabled ? "enabled" : "neutral";
    text = `${status.device_kind === "real" ? "Orthosis" : "Simulated"} · ${status.drive_state || "unknown"}`;
  }
  return (
    <a href="#/device" className={`badge badge-${kind}`} data-testid="device-badge" title={`Live link: ${link}`}>
      <span className={`dot dot-${link}`} aria-hidden="true" />
      {text}
    </a>
  );
}
