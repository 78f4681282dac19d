// What the patient feels of the orthosis when it should not push: the stopped (locked) orthosis
// holding against a moving leg, and the drive's own friction and inertia in transparent mode. The
// console only shows the torque the controller measures; how the drive stops is the drive's.

/** Below this the patient hardly feels the orthosis (a few N·m against a walking knee). */
export const FELT_TORQUE_NM = 3;

export function torqueFeelWarning(state: { stopped: boolean; mode: string; torqueNm: readonly number[] }): string {
  const seen = state.torqueNm.filter((x) => Number.isFinite(x)).map(Math.abs);
  const peak = seen.length ? Math.max(...seen) : 0;
  if (peak < FELT_TORQUE_NM) return "";
  const nm = `${peak.toFixed(1)} N·m`;
  if (state.stopped) {
    return `The stopped orthosis holds the knee where it is: it pushes back with up to ${nm} against the patient's movement. Ask the patient to stand still and relax the leg.`;
  }
  if (state.mode === "transparent") {
    return `Transparent mode still resists a little: up to ${nm} in the last 2 s (the drive's friction and inertia). The patient feels this.`;
  }
  return "";
}
