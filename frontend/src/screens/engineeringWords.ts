// The test results' words on the Engineering screen (kept apart from the screen for unit tests).

/** The coherence verdict in words that agree with the warnings shown beside it: the check passes
 * with dips of a single bin, which are then listed (controller/identify/frf.py CoherenceCheck). */
export function coherenceWords(result: { coherence_ok?: boolean | null; low_coherence_bands_hz?: number[][] }): string {
  if (result.coherence_ok == null) return "Not checked";
  const dips = result.low_coherence_bands_hz?.length ?? 0;
  if (!result.coherence_ok) return "Too low in places for a reliable estimate: see the warnings";
  return dips ? "Good enough over the band: below 0.90 only in narrow dips (see the warnings)" : "Good over the whole band (0.90 or above)";
}

/** The name of a file the controller stored, without the controller's folders. */
export function fileName(path: string): string {
  return path.split(/[\\/]/).pop() || path;
}
