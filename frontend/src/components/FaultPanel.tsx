// A latched fault in a therapist's words, with its Reset: the cause and the next step, the code
// and the controller's reason in a detail line for the engineer, and a reset that asks first and
// says, from the newest second of telemetry, when the stop would latch again at once.
import { useState } from "react";
import { api, call } from "../api/client";
import { messageOf, sentence } from "../api/errors";
import { faultWords, relatchRisk } from "../live/faultWords";
import { useLive } from "../live/LiveContext";
import { ConfirmDialog } from "./ui";

export function useFault(): { code: string; reason: string } {
  const { status, lastFault } = useLive();
  return { code: status.fault || lastFault?.code || "", reason: status.fault_reason || lastFault?.reason || "" };
}

/** "Knee torque passed 12 N·m — ask the patient to stand still, then Reset" */
export function FaultSentence(props: { code: string }) {
  const { status } = useLive();
  const w = faultWords(props.code, status.torque_limit_nm);
  return (
    <>
      <strong data-testid="fault-cause">{w.cause}</strong>
      <span className="stop-next"> — {w.next}.</span>
    </>
  );
}

export function FaultDetail(props: { code: string; reason: string }) {
  return (
    <span className="detail" data-testid="fault-detail">
      Detail for the engineer: {props.code}
      {props.reason ? ` · ${sentence(props.reason)}` : ""}
    </span>
  );
}

export function ResetFaultButton(props: { code: string; reason: string; onDone?: () => void; onError?: (msg: string) => void }) {
  const { conn, status, refreshStatus } = useLive();
  const [open, setOpen] = useState(false);
  const [busy, setBusy] = useState(false);
  const [warning, setWarning] = useState("");

  function ask() {
    // The newest second (torque: the newest half second) of what the orthosis measured.
    const ring = conn.ring;
    const t = ring.latest("t_s");
    const torque = ring.toArray("measured_torque_nm").slice(-ring.countSince(t - 0.5));
    const knee = ring.toArray("knee_angle_deg").slice(-ring.countSince(t - 1.0));
    setWarning(relatchRisk(props.code, status.torque_limit_nm, { torqueNm: torque, kneeDeg: knee }).warning);
    setOpen(true);
  }

  async function reset() {
    setOpen(false);
    setBusy(true);
    try {
      await call(api.POST("/api/device/reset-fault"));
      props.onDone?.();
    } catch (e) {
      props.onError?.(messageOf(e));
    } finally {
      setBusy(false);
      void refreshStatus();
    }
  }

  // A protective stop first ramps the torque down; the controller refuses a reset until it is done.
  const comingToRest = Boolean(status.enabled);
  return (
    <>
      {comingToRest ? (
        <span className="muted small" role="status" data-testid="coming-to-rest">
          Coming to rest…{" "}
        </span>
      ) : null}
      <button type="button" className="btn btn-primary" onClick={ask} disabled={busy || comingToRest}>
        Reset fault…
      </button>
      <ConfirmDialog open={open} title="Reset the fault?" confirmLabel="Reset fault" onCancel={() => setOpen(false)} onConfirm={() => void reset()}>
        <p>
          <FaultSentence code={props.code} />
        </p>
        {warning ? (
          <p className="notice notice-warn relatch" data-testid="relatch-warning">
            {warning}
          </p>
        ) : null}
        <p>Only reset when the patient is safe and the cause is understood. The orthosis stays off until the session is resumed or the device enabled again.</p>
        {open ? (
          <p>
            <FaultDetail code={props.code} reason={props.reason} />
          </p>
        ) : null}
      </ConfirmDialog>
    </>
  );
}
