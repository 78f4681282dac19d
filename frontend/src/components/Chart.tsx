// A uPlot chart for static data (session review, progress). Resizes with its container.
import { useEffect, useRef } from "react";
import uPlot from "uplot";
import { atLeastSpan, tickLabels } from "./ticks";

export interface SeriesSpec {
  label: string;
  stroke: string;
  scale?: string;
  dash?: number[];
  width?: number;
  /** Sparse series (progress across dates): a marker at each value, the line drawn across gaps. */
  markers?: boolean;
}

export interface AxisSpec {
  scale: string;
  label: string;
  side?: 1 | 3;
  /** The least span the auto range may shrink to (units of the axis). */
  minSpan?: number;
}

const numberTicks = (_u: uPlot, vals: number[], _i: number, _s: number, incr: number) => tickLabels(vals, incr);

export function baseAxes(xLabel: string, axes: AxisSpec[], timeX = false, logX = false): uPlot.Axis[] {
  return [
    { label: xLabel, stroke: "#334155", grid: { stroke: "#e2e8f0" }, ...(timeX || logX ? {} : { values: numberTicks }) },
    ...axes.map((a) => ({ scale: a.scale, label: a.label, side: a.side ?? 3, stroke: "#334155", grid: { stroke: a.side === 1 ? "transparent" : "#e2e8f0" }, values: numberTicks })),
  ];
}

export function seriesOf(specs: SeriesSpec[]): uPlot.Series[] {
  return [{}, ...specs.map((s) => ({ label: s.label, stroke: s.stroke, width: s.width ?? 2, scale: s.scale ?? "y", ...(s.dash ? { dash: s.dash } : {}), ...(s.markers ? { spanGaps: true, points: { show: true, size: 7 } } : {}) }))];
}

export function Chart(props: {
  title: string;
  data: uPlot.AlignedData;
  series: SeriesSpec[];
  xLabel: string;
  axes: AxisSpec[];
  height?: number;
  timeX?: boolean;
  /** A logarithmic x axis (frequency responses); x must be positive. */
  logX?: boolean;
  testId?: string;
  /** Room on either side of the data along x (units of x): markers at the ends stay whole. */
  xPad?: number;
}) {
  const box = useRef<HTMLDivElement>(null);
  const plot = useRef<uPlot | null>(null);
  const { data, series, xLabel, axes, height = 220, timeX = false, logX = false, xPad } = props;
  useEffect(() => {
    const el = box.current;
    if (!el) return;
    const opts: uPlot.Options = {
      width: Math.max(320, el.clientWidth),
      height,
      scales: {
        x: logX ? { time: false, distr: 3, log: 10 } : { time: timeX, ...(xPad ? { range: (_u: uPlot, lo: number, hi: number): uPlot.Range.MinMax => [lo - xPad, hi + xPad] } : {}) },
        ...Object.fromEntries(axes.flatMap((a) => (a.minSpan ? [[a.scale, { auto: true, range: (_u: uPlot, lo: number, hi: number) => atLeastSpan(lo, hi, a.minSpan!) }]] : []))),
      },
      series: seriesOf(series),
      axes: baseAxes(xLabel, axes, timeX, logX),
      legend: { live: true },
    };
    const u = new uPlot(opts, data, el);
    plot.current = u;
    const ro = typeof ResizeObserver !== "undefined" ? new ResizeObserver(() => u.setSize({ width: Math.max(320, el.clientWidth), height })) : null;
    ro?.observe(el);
    return () => {
      ro?.disconnect();
      u.destroy();
      plot.current = null;
    };
  }, [data, series, xLabel, axes, height, timeX, logX, xPad]);
  return (
    <figure className="chart" data-testid={props.testId} data-x-scale={logX ? "log" : "linear"}>
      <figcaption>{props.title}</figcaption>
      <div ref={box} />
    </figure>
  );
}
