// The torque the patient feels when the orthosis should not push (live/torqueFeel.ts), read from
// the telemetry ring twice a second: cheap, and it never holds up the charts or the stop button.
import { useEffect, useState } from "react";
import { useLive } from "../live/LiveContext";
import { torqueFeelWarning } from "../live/torqueFeel";

export function TorqueFeel(props: { stopped: boolean }) {
  const { conn, status } = useLive();
  const [warning, setWarning] = useState("");
  const { stopped } = props;
  const mode = status.mode ?? "";
  useEffect(() => {
    const read = () => {
      const ring = conn.ring;
      const torque = new Float64Array(ring.countSince(ring.latest("t_s") - 2.0));
      ring.copyInto("measured_torque_nm", torque, torque.length);
      setWarning(torqueFeelWarning({ stopped, mode, torqueNm: Array.from(torque) }));
    };
    read();
    const t = window.setInterval(read, 500);
    return () => window.clearInterval(t);
  }, [conn, stopped, mode]);
  if (!warning) return null;
  return (
    <div className="torque-feel" role="status" data-testid="torque-feel">
      {warning}
    </div>
  );
}
