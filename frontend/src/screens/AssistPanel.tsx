// Assist-as-needed in a live variable-impedance session: start it within per-phase bounds, freeze,
// reset or stop it, and follow the support each phase gets over the session.
import { useEffect, useMemo, useRef, useState } from "react";
import type uPlot from "uplot";
import { api, call } from "../api/client";
import { messageOf } from "../api/errors";
import type { components } from "../api/schema";
import { Chart, type AxisSpec, type SeriesSpec } from "../components/Chart";
import { fmt } from "../util/format";
import { useAsync } from "../util/useAsync";

type Session = components["schemas"]["SessionOut"];
type Assist = components["schemas"]["AssistOut"];
type Action = components["schemas"]["AssistIn"]["action"];

const COLOURS = ["#0f766e", "#b45309", "#7c3aed", "#0369a1", "#be123c", "#4d7c0f"];
const AXES: AxisSpec[] = [{ scale: "k", label: "Stiffness (N·m/rad)" }];

export function AssistPanel(props: { session: Session }) {
  const pathP = { params: { path: { session_id: props.session.id } } };
  const versionId = props.session.schedule_version_id;
  const version = useAsync(
    () => (versionId ? call(api.GET("/api/schedule-versions/{version_id}", { params: { path: { version_id: versionId } } })) : Promise.resolve(null)),
    [versionId],
  );
  const phases = version.data?.phases ?? [];
  const [minK, setMinK] = useState<number[]>([]);
  const [maxK, setMaxK] = useState<number[]>([]);
  const [assist, setAssist] = useState<Assist | null>(null);
  const [history, setHistory] = useState<{ t: number; k: number[] }[]>([]);
  const [msg, setMsg] = useState("");
  // A failed look says so until a look is answered again (apart from the actions' messages).
  const [lookMsg, setLookMsg] = useState("");
  // Bumped by an action as it is sent and once it is answered: a look asked before that is older
  // than the action's own answer, and is dropped.
  const epoch = useRef(0);
  const live = props.session.state === "running" || props.session.state === "paused";

  useEffect(() => {
    if (phases.length === 0) return;
    setMinK(phases.map((p) => Math.round(p.stiffness_nm_per_rad * 0.25)));
    setMaxK(phases.map((p) => Math.min(150, Math.round(p.stiffness_nm_per_rad * 2))));
  }, [version.data]); // eslint-disable-line react-hooks/exhaustive-deps

  // Follow the support while it adapts, and whether the patient's pace is found, once a second while
  // the session is live: the next look is set when this one ends, answered or not (one at a time).
  const [looks, setLooks] = useState(0);
  const shown = live && props.session.mode === "variable_impedance";
  useEffect(() => {
    if (!shown) return;
    let gone = false;
    const timer = window.setTimeout(async () => {
      const asked = epoch.current;
      try {
        // A look that hangs would hold back every later one: it gives up after 5 s.
        const next = await call(api.GET("/api/sessions/{session_id}/assist", { ...pathP, signal: AbortSignal.timeout(5000) }));
        if (gone || asked !== epoch.current) return;
        setAssist(next);
        setLookMsg("");
        if (next.active) setHistory((h) => [...h, { t: Date.now() / 1000, k: next.stiffness_nm_per_rad }].slice(-3600));
      } catch (e) {
        if (!gone) setLookMsg(messageOf(e));
      } finally {
        if (!gone) setLooks((n) => n + 1);
      }
    }, 1000);
    return () => {
      gone = true;
      window.clearTimeout(timer);
    };
  }, [looks, shown]); // eslint-disable-line react-hooks/exhaustive-deps

  async function act(action: Action, done: string) {
    setMsg("");
    epoch.current += 1;
    try {
      const body =
        action === "start"
          ? { action, bounds: phases.map((_, i) => ({ min_nm_per_rad: minK[i] ?? 0, max_nm_per_rad: maxK[i] ?? 150 })) }
          : { action };
      const next = await call(api.POST("/api/sessions/{session_id}/assist", { ...pathP, body }));
      epoch.current += 1;
      setAssist(next);
      if (action === "start") setHistory([{ t: Date.now() / 1000, k: next.stiffness_nm_per_rad }]);
      setMsg(done);
    } catch (e) {
      setMsg(messageOf(e));
    }
  }

  const series = useMemo<SeriesSpec[]>(
    () => phases.map((p, i) => ({ label: `${p.start_percent}–${p.end_percent} % (N·m/rad)`, stroke: COLOURS[i % COLOURS.length] ?? "#334155", scale: "k" })),
    [phases],
  );
  const plot = useMemo<uPlot.AlignedData | null>(() => {
    if (history.length < 2) return null;
    const t0 = history[0]?.t ?? 0;
    return [history.map((h) => Math.round(h.t - t0)), ...phases.map((_, i) => history.map((h) => h.k[i] ?? null))];
  }, [history, phases]);

  if (props.session.mode !== "variable_impedance" || phases.length === 0) return null;
  return (
    <div className="card" data-testid="assist-panel">
      <h2>Assist as needed</h2>
      <p className="muted small">
        Each phase's stiffness adapts every gait cycle: less while the patient follows the trajectory, more when the knee falls behind, never
        outside the bounds, never by more than 5 N·m/rad a cycle.
      </p>
      {/* Paused, the spring is off whatever the estimate says (and a procedure may be moving the knee). */}
      {assist?.follows_pace && props.session.state === "running" ? (
        <p className="small" data-testid="assist-pace">
          {assist.pace_locked
            ? "Following the patient's pace."
            : "Finding the patient's pace: the spring joins in once the strides come at a steady pace; until then it gives no support and nothing adapts."}
        </p>
      ) : null}
      <table className="table assist-table">
        <thead>
          <tr>
            <th scope="col">Gait cycle</th>
            <th scope="col">Lowest</th>
            <th scope="col">Highest</th>
            <th scope="col" className="num">
              Support now
            </th>
          </tr>
        </thead>
        <tbody>
          {phases.map((p, i) => (
            <tr key={p.start_percent}>
              <td>
                {p.start_percent}–{p.end_percent} %
              </td>
              <td>
                <input type="number" min={0} max={150} aria-label={`Lowest stiffness ${p.start_percent}–${p.end_percent} %`} value={minK[i] ?? 0} disabled={!!assist?.active} onChange={(e) => setMinK(minK.map((x, j) => (j === i ? Number(e.target.value) : x)))} />
              </td>
              <td>
                <input type="number" min={0} max={150} aria-label={`Highest stiffness ${p.start_percent}–${p.end_percent} %`} value={maxK[i] ?? 150} disabled={!!assist?.active} onChange={(e) => setMaxK(maxK.map((x, j) => (j === i ? Number(e.target.value) : x)))} />
              </td>
              <td className="num" data-testid={`assist-support-${i}`}>
                {fmt(assist?.active ? assist.stiffness_nm_per_rad[i] : p.stiffness_nm_per_rad, "N·m/rad")}
              </td>
            </tr>
          ))}
        </tbody>
      </table>
      <div className="actions">
        {!assist?.active ? (
          <button type="button" className="btn btn-primary" disabled={!live} onClick={() => void act("start", "Assist as needed started.")}>
            Start assist as needed
          </button>
        ) : (
          <>
            {assist.frozen ? (
              <button type="button" className="btn" onClick={() => void act("resume", "Adapting again.")}>
                Resume adapting
              </button>
            ) : (
              <button type="button" className="btn" onClick={() => void act("freeze", "Support held where it is.")}>
                Freeze
              </button>
            )}
            <button type="button" className="btn" onClick={() => void act("reset", "Back to the schedule's values.")}>
              Reset
            </button>
            <button type="button" className="btn" onClick={() => void act("stop", "Assist as needed stopped.")}>
              Stop adapting
            </button>
          </>
        )}
      </div>
      {assist?.active ? (
        <p className="small muted">
          {assist.cycle} gait cycles, {assist.changes} changes, {assist.unsteady_cycles} left as they were (walk not steady){assist.frozen ? ", frozen" : ""}.
        </p>
      ) : null}
      {msg ? (
        <p className="small" role="status">
          {msg}
        </p>
      ) : null}
      {lookMsg ? (
        <p className="small" role="status" data-testid="assist-look-error">
          {lookMsg}
        </p>
      ) : null}
      {plot ? <Chart title="Support per phase over the session" data={plot} series={series} axes={AXES} xLabel="Time (s)" testId="assist-chart" /> : null}
    </div>
  );
}
