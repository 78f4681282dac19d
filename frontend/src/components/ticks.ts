// Axis tick labels with as many decimals as the tick spacing needs. uPlot's default formats with
// Intl.NumberFormat (3 decimals at most), so on a narrow range (a resting knee's torque spans a few
// thousandths of a N·m) neighbouring ticks read the same ("0.001, 0.001, 0.002").

/** Decimals that tell ticks `incr` apart: 0.5 -> 1, 0.25 -> 2, 5 -> 0. */
export function tickDecimals(incr: number): number {
  if (!Number.isFinite(incr) || incr <= 0) return 0;
  let d = 0;
  while (d < 8 && Math.abs(Math.round(incr * 10 ** d) - incr * 10 ** d) > 1e-9 * 10 ** d) d++;
  return d;
}

export function tickLabels(splits: readonly (number | null)[], incr: number): string[] {
  const d = tickDecimals(incr);
  return splits.map((v) => {
    if (v === null || !Number.isFinite(v)) return "";
    const text = v.toFixed(d);
    return /^-0(\.0*)?$/.test(text) ? text.slice(1) : text; // no "-0.0"
  });
}

/** A scale's range with at least `minSpan` between its ends, centred on the data: the torque of a
 * resting knee is drawn as the flat line it is, not as noise blown up to the chart's height. */
export function atLeastSpan(min: number | null, max: number | null, minSpan: number): [number, number] {
  // No data yet: uPlot may pass nulls or infinities, and a NaN range would stall its tick search.
  const lo = min !== null && Number.isFinite(min) ? min : max !== null && Number.isFinite(max) ? max : 0;
  const hi = max !== null && Number.isFinite(max) ? max : lo;
  if (hi - lo >= minSpan) return [lo, hi];
  const mid = (lo + hi) / 2;
  return [mid - minSpan / 2, mid + minSpan / 2];
}
