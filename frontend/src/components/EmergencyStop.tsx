// The emergency stop: in the app shell on every screen, and bound to the Escape key anywhere in
// the console (even while typing in a field). It sends the stop over HTTP and over the live socket,
// whichever arrives first wins; the drive then needs an explicit fault reset on the device panel.
import { useCallback, useEffect, useRef, useState } from "react";
import { api } from "../api/client";
import { useLive } from "../live/LiveContext";

export const ESTOP_KEY = "Escape";
/** Dispatched on window once a stop has been sent, so open screens can reload what it changed. */
export const ESTOP_EVENT = "genu:estop";

export function EmergencyStop() {
  const { conn, refreshStatus, status } = useLive();
  // "confirmed" only when the server says the controller took the stop; the socket path alone
  // cannot confirm anything, so the console never claims more than it knows.
  const [state, setState] = useState<"idle" | "sending" | "confirmed" | "unconfirmed">("idle");

  const stop = useCallback(async () => {
    setState("sending");
    conn.sendEstop();
    try {
      const { response } = await api.POST("/api/device/estop", {
        body: { reason: "Emergency stop pressed on the console" },
      });
      setState(response.ok ? "confirmed" : "unconfirmed");
    } catch {
      setState("unconfirmed");
    }
    window.dispatchEvent(new Event(ESTOP_EVENT));
    void refreshStatus();
  }, [conn, refreshStatus]);

  // "Stopped" stays until the fault it latched is reset (or the device moves again).
  const faulted = Boolean(status.fault);
  const wasFaulted = useRef(false);
  useEffect(() => {
    if (wasFaulted.current && !faulted) setState("idle");
    wasFaulted.current = faulted;
  }, [faulted]);
  useEffect(() => {
    if (status.enabled) setState("idle");
  }, [status.enabled]);

  useEffect(() => {
    const onKey = (e: KeyboardEvent) => {
      if (e.key === ESTOP_KEY) {
        e.preventDefault();
        void stop();
      }
    };
    window.addEventListener("keydown", onKey, { capture: true });
    return () => window.removeEventListener("keydown", onKey, { capture: true });
  }, [stop]);

  return (
    <div className="estop-wrap">
      <button
        type="button"
        className="estop"
        data-testid="estop"
        onClick={() => void stop()}
        aria-keyshortcuts={ESTOP_KEY}
        title="Emergency stop (key: Esc)"
      >
        <span className="estop-label">STOP</span>
        <span className="estop-key">Esc</span>
      </button>
      <span className="estop-state" role="status" aria-live="assertive">
        {state === "sending" ? "Stopping…" : state === "confirmed" ? "Stopped" : state === "unconfirmed" ? "Stop NOT confirmed — use the hardware stop" : ""}
      </span>
    </div>
  );
}
