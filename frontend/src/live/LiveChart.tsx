// A live uPlot chart fed from the telemetry ring. Drawing happens in requestAnimationFrame and only
// when new samples arrived, reading the newest window straight from the ring: the chart can never
// fall behind the data (old samples are simply overwritten), and a slow frame skips, never queues.
import { useEffect, useRef } from "react";
import uPlot from "uplot";
import { mmss } from "../util/format";
import type { Channel, TelemetryRing } from "./ring";

export { mmss } from "../util/format";

/** Series line width (CSS px; uPlot scales it by the device pixel ratio). */
export const LINE_WIDTH_PX = 1;

export interface LiveSeries {
  channel: Channel;
  label: string;
  stroke: string;
  scale?: string;
  dash?: number[];
  paths?: "stepped";
}

export interface LiveAxis {
  scale: string;
  label: string;
  side?: 1 | 3;
  range?: [number, number];
  values?: (v: number) => string;
}

/**
 * `frozen`: the chart keeps what it shows (after a stop) while the ring goes on filling.
 * `originS`: the controller time of the session's start, so that the time axis reads session time.
 */
export function LiveChart(props: { ring: TelemetryRing; title: string; series: LiveSeries[]; axes: LiveAxis[]; windowS?: number; height?: number; testId?: string; frozen?: boolean; originS?: number | null }) {
  const box = useRef<HTMLDivElement>(null);
  const fpsRef = useRef<HTMLSpanElement>(null);
  const frozen = useRef(false);
  frozen.current = props.frozen ?? false;
  const origin = useRef<number | null>(null);
  origin.current = props.originS ?? null;
  const { ring, series, axes, windowS = 10, height = 200 } = props;

  useEffect(() => {
    const el = box.current;
    if (!el) return;
    const cap = ring.capacity;
    const buffers = [new Float64Array(cap), ...series.map(() => new Float64Array(cap))];
    const scales: uPlot.Scales = { x: { time: false, range: (_u, _min, max) => [max - windowS, max] } };
    for (const a of axes) scales[a.scale] = a.range ? { range: a.range } : { auto: true };
    const opts: uPlot.Options = {
      width: Math.max(320, el.clientWidth),
      height,
      pxAlign: false,
      cursor: { show: false },
      legend: { show: true, live: false },
      scales,
      series: [
        { label: "t (s)" },
        ...series.map((s) => ({
          label: s.label,
          stroke: s.stroke,
          // One CSS pixel: where the canvas is drawn on the CPU (software raster, as on a tablet
          // without GPU raster) a one-device-pixel line takes Skia's hairline path, about 3.5x
          // cheaper than an anti-aliased 2 px stroke (3 charts: 21 -> 6 ms per frame), and that
          // time is the main thread's, which also delivers the next samples and the stop button.
          width: LINE_WIDTH_PX,
          scale: s.scale ?? axes[0]?.scale ?? "y",
          ...(s.dash ? { dash: s.dash } : {}),
          ...(s.paths === "stepped" ? { paths: uPlot.paths.stepped!({ align: 1 }) } : {}),
        })),
      ],
      axes: [
        {
          label: "Session time (min:s)",
          stroke: "#334155",
          grid: { stroke: "#e2e8f0" },
          values: (_u: uPlot, vals: number[]) => vals.map((v) => (origin.current === null ? mmss(v) : mmss(v - origin.current))),
        },
        ...axes.map((a) => ({
          scale: a.scale,
          label: a.label,
          side: a.side ?? 3,
          stroke: "#334155",
          grid: { stroke: a.side === 1 ? "transparent" : "#e2e8f0" },
          ...(a.values ? { values: (_u: uPlot, vals: number[]) => vals.map((v) => a.values!(v)) } : {}),
        })),
      ],
    };
    const empty: uPlot.AlignedData = [new Float64Array(0), ...series.map(() => new Float64Array(0))];
    const u = new uPlot(opts, empty, el);
    let raf = 0;
    let lastVersion = -1;
    let frames = 0;
    let totalFrames = 0;
    let fpsT0 = performance.now();
    const draw = () => {
      raf = requestAnimationFrame(draw);
      const now = performance.now();
      if (now - fpsT0 >= 1000) {
        const fps = Math.round((frames * 1000) / (now - fpsT0));
        el.dataset.fps = String(fps);
        if (fpsRef.current) fpsRef.current.textContent = `${fps} fps`;
        frames = 0;
        fpsT0 = now;
      }
      if (ring.version === lastVersion || frozen.current) return;
      lastVersion = ring.version;
      // Only the visible window (plus one sample at its left edge) goes to uPlot.
      const want = Math.min(ring.length, ring.countSince(ring.latest("t_s") - windowS) + 1);
      const n = ring.copyInto("t_s", buffers[0]!, want);
      series.forEach((s, i) => ring.copyInto(s.channel, buffers[i + 1]!, want));
      u.setData(buffers.map((b) => b.subarray(0, n)) as unknown as uPlot.AlignedData);
      frames += 1;
      totalFrames += 1;
      el.dataset.frames = String(totalFrames); // read by frontend/bench/live_fps.py
    };
    raf = requestAnimationFrame(draw);
    const ro = typeof ResizeObserver !== "undefined" ? new ResizeObserver(() => u.setSize({ width: Math.max(320, el.clientWidth), height })) : null;
    ro?.observe(el);
    return () => {
      cancelAnimationFrame(raf);
      ro?.disconnect();
      u.destroy();
    };
  }, [ring, series, axes, windowS, height]);

  return (
    <figure className="chart live-chart" data-testid={props.testId}>
      <figcaption>
        {props.title} {props.frozen ? <span className="muted small">(held at the stop)</span> : null} <span className="fps muted small" ref={fpsRef} aria-hidden="true" />
      </figcaption>
      <div ref={box} />
    </figure>
  );
}
