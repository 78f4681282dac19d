/** Phase in degrees without the ±180° jumps of atan2: each step of more than 180° between neighbours
 * is taken the short way round (numpy.unwrap's rule), so a lag that grows past −180° reads on. */
export function unwrapDeg(phase: readonly number[]): number[] {
  const out: number[] = [];
  let offset = 0;
  for (let i = 0; i < phase.length; i++) {
    const p = phase[i]!;
    if (i > 0 && Number.isFinite(p) && Number.isFinite(phase[i - 1]!)) {
      const step = p - phase[i - 1]!;
      offset -= 360 * Math.round(step / 360);
    }
    out.push(p + offset);
  }
  return out;
}
