// Stiffness and damping over the gait cycle, edited directly: drag a round handle up or down to
// change a phase's stiffness, a square handle for its damping, a boundary bar sideways to move the
// phase change. Every handle is focusable and moves with the arrow keys (Shift = bigger steps).
import { useRef, useState, type KeyboardEvent, type PointerEvent } from "react";
import type { Phase } from "../api/types";
import { LIMITS, moveBoundary, setGain } from "./model";

const W = 760;
const H = 280;
const PAD = { l: 56, r: 56, t: 16, b: 40 };
const PW = W - PAD.l - PAD.r;
const PH = H - PAD.t - PAD.b;
const K_MAX = LIMITS.stiffness_nm_per_rad.max;
const B_MAX = LIMITS.damping_nm_s_per_rad.max;

const x = (pct: number) => PAD.l + (pct / 100) * PW;
const yK = (k: number) => PAD.t + PH - (k / K_MAX) * PH;
const yB = (b: number) => PAD.t + PH - (b / B_MAX) * PH;

type Drag = { kind: "k" | "b"; i: number } | { kind: "edge"; i: number } | null;

export function ScheduleChart(props: { phases: Phase[]; onChange: (p: Phase[]) => void; readOnly?: boolean; stancePercent?: number }) {
  const { phases, onChange, readOnly = false } = props;
  const svg = useRef<SVGSVGElement>(null);
  const [drag, setDrag] = useState<Drag>(null);

  function toLocal(e: PointerEvent): { pct: number; k: number; b: number } {
    const r = svg.current!.getBoundingClientRect();
    const sx = ((e.clientX - r.left) / r.width) * W;
    const sy = ((e.clientY - r.top) / r.height) * H;
    const frac = 1 - (sy - PAD.t) / PH;
    return { pct: ((sx - PAD.l) / PW) * 100, k: frac * K_MAX, b: frac * B_MAX };
  }

  function onMove(e: PointerEvent) {
    if (!drag || readOnly) return;
    const p = toLocal(e);
    if (drag.kind === "k") onChange(setGain(phases, drag.i, "stiffness_nm_per_rad", p.k));
    else if (drag.kind === "b") onChange(setGain(phases, drag.i, "damping_nm_s_per_rad", p.b));
    else onChange(moveBoundary(phases, drag.i, p.pct));
  }

  function start(d: Drag) {
    return (e: PointerEvent) => {
      if (readOnly) return;
      (e.target as Element).setPointerCapture?.(e.pointerId);
      setDrag(d);
    };
  }

  function keys(d: NonNullable<Drag>) {
    return (e: KeyboardEvent) => {
      if (readOnly) return;
      const big = e.shiftKey ? 10 : 1;
      const up = e.key === "ArrowUp" || e.key === "ArrowRight" ? 1 : e.key === "ArrowDown" || e.key === "ArrowLeft" ? -1 : 0;
      if (!up) return;
      e.preventDefault();
      const ph = phases[d.i]!;
      if (d.kind === "k") onChange(setGain(phases, d.i, "stiffness_nm_per_rad", ph.stiffness_nm_per_rad + up * big));
      else if (d.kind === "b") onChange(setGain(phases, d.i, "damping_nm_s_per_rad", ph.damping_nm_s_per_rad + (up * big) / 2));
      else onChange(moveBoundary(phases, d.i, ph.end_percent + up * big));
    };
  }

  const kPath = phases.map((p, i) => `${i === 0 ? "M" : "L"}${x(p.start_percent)},${yK(p.stiffness_nm_per_rad)} L${x(p.end_percent)},${yK(p.stiffness_nm_per_rad)}`).join(" ");
  const bPath = phases.map((p, i) => `${i === 0 ? "M" : "L"}${x(p.start_percent)},${yB(p.damping_nm_s_per_rad)} L${x(p.end_percent)},${yB(p.damping_nm_s_per_rad)}`).join(" ");
  const ticksK = [0, 50, 100, 150, 200];
  const ticksB = [0, 5, 10, 15, 20];
  const ticksX = [0, 20, 40, 60, 80, 100];
  const stance = props.stancePercent ?? 60;

  return (
    <svg
      ref={svg}
      className={`schedule-chart${readOnly ? " readonly" : ""}`}
      viewBox={`0 0 ${W} ${H}`}
      role="group"
      aria-label="Stiffness and damping over the gait cycle"
      onPointerMove={onMove}
      onPointerUp={() => setDrag(null)}
      onPointerCancel={() => setDrag(null)}
      data-testid="schedule-chart"
    >
      <rect x={x(0)} y={PAD.t} width={x(stance) - x(0)} height={PH} className="stance-band" />
      <text x={x(stance / 2)} y={PAD.t + 14} className="band-label" textAnchor="middle">
        stance
      </text>
      <text x={x((stance + 100) / 2)} y={PAD.t + 14} className="band-label" textAnchor="middle">
        swing
      </text>
      {ticksK.map((k) => (
        <g key={`k${k}`}>
          <line x1={PAD.l} x2={W - PAD.r} y1={yK(k)} y2={yK(k)} className="gridline" />
          <text x={PAD.l - 6} y={yK(k) + 4} textAnchor="end" className="tick tick-k">
            {k}
          </text>
        </g>
      ))}
      {ticksB.map((b) => (
        <text key={`b${b}`} x={W - PAD.r + 6} y={yB(b) + 4} className="tick tick-b">
          {b}
        </text>
      ))}
      {ticksX.map((p) => (
        <text key={`x${p}`} x={x(p)} y={H - PAD.b + 18} textAnchor="middle" className="tick">
          {p}
        </text>
      ))}
      <text x={W / 2} y={H - 4} textAnchor="middle" className="axis-label">
        Gait cycle (%)
      </text>
      <text transform={`translate(14 ${PAD.t + PH / 2}) rotate(-90)`} textAnchor="middle" className="axis-label tick-k">
        Stiffness (N·m/rad)
      </text>
      <text transform={`translate(${W - 10} ${PAD.t + PH / 2}) rotate(90)`} textAnchor="middle" className="axis-label tick-b">
        Damping (N·m·s/rad)
      </text>
      <path d={bPath} className="line-b" />
      <path d={kPath} className="line-k" />
      {phases.slice(0, -1).map((p, i) => (
        <rect
          key={`e${i}`}
          x={x(p.end_percent) - 5}
          y={PAD.t}
          width={10}
          height={PH}
          className="edge-handle"
          tabIndex={readOnly ? -1 : 0}
          role="slider"
          aria-label={`Boundary between phase ${i + 1} and ${i + 2}`}
          aria-valuemin={0}
          aria-valuemax={100}
          aria-valuenow={p.end_percent}
          aria-valuetext={`${p.end_percent} %`}
          onPointerDown={start({ kind: "edge", i })}
          onKeyDown={keys({ kind: "edge", i })}
        />
      ))}
      {phases.map((p, i) => {
        const cx = x((p.start_percent + p.end_percent) / 2);
        return (
          <g key={`h${i}`}>
            <rect
              x={cx - 7}
              y={yB(p.damping_nm_s_per_rad) - 7}
              width={14}
              height={14}
              className="handle handle-b"
              tabIndex={readOnly ? -1 : 0}
              role="slider"
              aria-label={`Damping of phase ${i + 1}`}
              aria-valuemin={0}
              aria-valuemax={B_MAX}
              aria-valuenow={p.damping_nm_s_per_rad}
              aria-valuetext={`${p.damping_nm_s_per_rad} N·m·s/rad`}
              onPointerDown={start({ kind: "b", i })}
              onKeyDown={keys({ kind: "b", i })}
            />
            <circle
              cx={cx}
              cy={yK(p.stiffness_nm_per_rad)}
              r={9}
              className="handle handle-k"
              tabIndex={readOnly ? -1 : 0}
              role="slider"
              aria-label={`Stiffness of phase ${i + 1}`}
              aria-valuemin={0}
              aria-valuemax={K_MAX}
              aria-valuenow={p.stiffness_nm_per_rad}
              aria-valuetext={`${p.stiffness_nm_per_rad} N·m/rad`}
              data-testid={`k-handle-${i}`}
              onPointerDown={start({ kind: "k", i })}
              onKeyDown={keys({ kind: "k", i })}
            />
            <text x={cx} y={yK(p.stiffness_nm_per_rad) - 14} textAnchor="middle" className="value-label">
              {p.stiffness_nm_per_rad}
            </text>
          </g>
        );
      })}
    </svg>
  );
}
