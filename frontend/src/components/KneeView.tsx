// The Viser 3D knee view, run by the backend (backend/viser_scene.py) and embedded here through the
// backend's login on this origin (backend/viser_proxy.py): the live view on the live-session screen,
// and the replay of a recorded session, moved by a time slider, on the session review.
import { useEffect, useRef, useState } from "react";
import { api, call } from "../api/client";
import { messageOf } from "../api/errors";
import type { components } from "../api/schema";
import { phaseLabel } from "../live/phases";
import { fmt, mmss } from "../util/format";
import { Notice } from "./ui";

type ReplayInfo = components["schemas"]["ReplayOut"];
type Pose = components["schemas"]["PoseOut"];

/** WebGL renderers that draw on the CPU (Chrome's SwiftShader, Mesa's llvmpipe and softpipe). */
const SOFTWARE_RENDERER = /swiftshader|llvmpipe|softpipe|software/i;

/** How this browser draws WebGL: on a graphics processor, in software on the CPU, or not at all. */
export type WebGlDrawing = "gpu" | "software" | "none";

/** How a WebGL context draws (null: the browser gave none): its renderer names a CPU rasteriser or not. */
export function webGlDrawingOf(gl: WebGLRenderingContext | null): WebGlDrawing {
  if (!gl) return "none";
  const info = gl.getExtension("WEBGL_debug_renderer_info");
  const renderer = String(gl.getParameter(info ? info.UNMASKED_RENDERER_WEBGL : gl.RENDERER));
  return SOFTWARE_RENDERER.test(renderer) ? "software" : "gpu";
}

let webGl: WebGlDrawing | undefined;

/** How this browser draws WebGL (probed once, with a throwaway context). */
export function webGlDrawing(): WebGlDrawing {
  if (webGl !== undefined) return webGl;
  webGl = "none";
  try {
    const gl = document.createElement("canvas").getContext("webgl");
    webGl = webGlDrawingOf(gl);
    gl?.getExtension("WEBGL_lose_context")?.loseContext();
  } catch {
    /* no WebGL at all */
  }
  return webGl;
}

/** Whether this browser renders WebGL in software. */
export function rendersWebGlInSoftware(): boolean {
  return webGlDrawing() === "software";
}

/**
 * The view's page URL as the console embeds it. Where WebGL is drawn on the CPU, the view renders
 * at half resolution (viser's `fixedDpr`): a frame then costs about a quarter, which keeps the view
 * at its 30 Hz and leaves the CPU to the live charts; with a GPU the view keeps full resolution.
 */
export function embeddedViewUrl(url: string, software: boolean = rendersWebGlInSoftware()): string {
  if (!software) return url;
  const u = new URL(url, "http://console.invalid");
  u.searchParams.set("fixedDpr", "0.5");
  // The backend names the view by its path on this origin (the login's cookie goes with it).
  return url.startsWith("/") ? `${u.pathname}${u.search}` : u.toString();
}

/** The view's page, framed; where the browser cannot draw WebGL, that said instead (the viewer's own
 * notices are hidden in its page, backend/viser_chrome.py). */
function ViewFrame(props: { url: string; title: string; testId: string }) {
  if (webGlDrawing() === "none") {
    return (
      <p className="small muted" data-testid="knee-view-no-webgl">
        This browser cannot draw 3D (its WebGL is switched off or missing). The charts and read-outs show the same session.
      </p>
    );
  }
  return <iframe className="viser" src={embeddedViewUrl(props.url)} title={props.title} data-testid={props.testId} />;
}

/** Where the console remembers, per browser, that the live 3D view is hidden. */
export const LIVE_VIEW_HIDDEN_KEY = "genu.liveKneeView.hidden";

type PreferenceStore = Pick<Storage, "getItem" | "setItem" | "removeItem">;

function browserStore(): PreferenceStore | null {
  try {
    return window.localStorage;
  } catch {
    return null; // storage refused (a private window's policy, say): the choice lasts this page only
  }
}

/** Whether this browser was told to hide the live 3D view (it is shown unless told otherwise). */
export function liveViewHidden(store: PreferenceStore | null = browserStore()): boolean {
  try {
    return store?.getItem(LIVE_VIEW_HIDDEN_KEY) === "1";
  } catch {
    return false;
  }
}

export function rememberLiveViewHidden(hidden: boolean, store: PreferenceStore | null = browserStore()): void {
  try {
    if (hidden) store?.setItem(LIVE_VIEW_HIDDEN_KEY, "1");
    else store?.removeItem(LIVE_VIEW_HIDDEN_KEY);
  } catch {
    /* not remembered: it still holds on this page */
  }
}

/**
 * The live view: the backend's scene follows the newest telemetry sample by itself. It can be
 * hidden, and the browser remembers that: on a tablet that draws WebGL on its CPU the 3D view takes
 * the time the live charts need (`genu bench live` measures both ways), and a therapist who wants
 * smooth charts switches it off there. Hidden, its page is unloaded, so it draws nothing.
 */
export function LiveKneeView() {
  const [url, setUrl] = useState<string | null | undefined>(undefined);
  const [hidden, setHidden] = useState(liveViewHidden);
  useEffect(() => {
    api
      .GET("/api/viser")
      .then(({ data, response }) => setUrl(response.ok && data?.url ? data.url : null))
      .catch(() => setUrl(null));
  }, []);
  const toggle = (
    <button
      type="button"
      className="btn"
      data-testid="knee-view-toggle"
      onClick={() => {
        rememberLiveViewHidden(!hidden);
        setHidden(!hidden);
      }}
    >
      {hidden ? "Show the 3D view" : "Hide the 3D view"}
    </button>
  );
  if (url === undefined) return <p className="muted">Starting the 3D view…</p>;
  if (url === null) return <p className="muted">The 3D view is not available.</p>;
  if (hidden) {
    return (
      <>
        <p className="small muted" data-testid="knee-view-hidden">
          The 3D view is hidden in this browser. The charts and read-outs show the same session.
        </p>
        {toggle}
      </>
    );
  }
  return (
    <>
      <ViewFrame url={url} title="3D view of the knee and orthosis" testId="knee-view" />
      <p className="small muted">Shank posed from the measured knee angle; the ghost is the reference, the arc the measured torque, the colour the gait phase.</p>
      {rendersWebGlInSoftware() ? (
        <p className="small muted" data-testid="knee-view-software">
          This browser draws 3D without a graphics processor, which slows the live charts. Hide the 3D view if they lag.
        </p>
      ) : null}
      {toggle}
    </>
  );
}

function PoseLine(props: { pose: Pose | null; originS: number }) {
  const p = props.pose;
  if (!p) return null;
  return (
    <p className="small" data-testid="replay-pose" data-knee-angle-deg={p.knee_angle_deg} data-t-s={p.t_s} data-session-t-s={p.t_s - props.originS}>
      At {mmss(p.t_s - props.originS)}: knee {fmt(p.knee_angle_deg, "°")}, reference {fmt(p.reference_angle_deg, "°")}, torque {fmt(p.torque_nm, "N·m", 1)}
      {p.gait_phase ? `, ${phaseLabel(p.gait_phase)}` : ""}
    </p>
  );
}

/**
 * The replay of a recorded session: loaded into the backend's replay scene on request; the slider
 * seeks it. At most one seek is in flight; while it runs, further slider moves only update the time
 * to send next, so the view follows the newest slider position, never a queue of old ones.
 */
export function ReplayKneeView(props: { sessionId: number }) {
  const id = props.sessionId;
  const [info, setInfo] = useState<ReplayInfo | null>(null);
  const [t, setT] = useState(0);
  const [pose, setPose] = useState<Pose | null>(null);
  const [error, setError] = useState("");
  const [loading, setLoading] = useState(false);
  const inFlight = useRef(false);
  const wanted = useRef<number | null>(null);

  async function load() {
    setError("");
    setLoading(true);
    try {
      const r = await call(api.POST("/api/sessions/{session_id}/replay", { params: { path: { session_id: id } } }));
      setInfo(r);
      setT(0);
      setPose(r.pose);
    } catch (e) {
      setError(messageOf(e));
    } finally {
      setLoading(false);
    }
  }

  async function pump() {
    if (inFlight.current) return;
    inFlight.current = true;
    try {
      while (wanted.current !== null) {
        const next = wanted.current;
        wanted.current = null;
        const p = await call(api.POST("/api/sessions/{session_id}/replay/seek", { params: { path: { session_id: id } }, body: { t_s: next } }));
        setPose(p);
      }
      setError("");
    } catch (e) {
      setError(messageOf(e));
    } finally {
      inFlight.current = false;
    }
  }

  /** `value`: session time on the slider; sent as the controller time the backend takes, kept
   * inside the recording's span (start + span can land a rounding step beyond its end). */
  function seek(value: number) {
    if (!info) return;
    setT(value);
    wanted.current = Math.min(info.t_end_s, Math.max(info.t_start_s, info.t_start_s + value));
    void pump();
  }

  if (!info) {
    return (
      <>
        {error ? <Notice>{error}</Notice> : null}
        <button type="button" className="btn" disabled={loading} onClick={() => void load()}>
          {loading ? "Loading the 3D replay…" : "Replay in 3D"}
        </button>
      </>
    );
  }
  const span = info.t_end_s - info.t_start_s;
  return (
    <>
      {error ? <Notice>{error}</Notice> : null}
      <ViewFrame url={info.url} title="3D replay of the recorded knee motion" testId="replay-view" />
      <div className="slider-row">
        <label htmlFor="replay-time" className="small">
          Time
        </label>
        <input
          id="replay-time"
          type="range"
          aria-label="Replay time"
          min={0}
          max={span > 0 ? span : 0}
          step={span > 0 ? Math.max(span / 2000, 0.005) : 1}
          value={t}
          aria-valuetext={`${mmss(t)} of ${mmss(span)}`}
          onChange={(e) => seek(Number(e.target.value))}
        />
        <output htmlFor="replay-time" data-testid="replay-time-shown">
          {mmss(t)} / {mmss(span)}
        </output>
      </div>
      <PoseLine pose={pose} originS={info.t_start_s} />
      <p className="small muted">
        {info.samples} poses over {mmss(span)} of session time, one per {info.stride} recorded samples.
      </p>
    </>
  );
}
