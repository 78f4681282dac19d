import { describe, expect, it } from "vitest";
import { coherenceWords, fileName } from "./engineeringWords";

describe("coherenceWords", () => {
  it("never calls the coherence good without a word about the dips the warnings list", () => {
    const words = coherenceWords({ coherence_ok: true, low_coherence_bands_hz: [[3.1, 3.1]] });
    expect(words).toContain("below 0.90");
    expect(words).not.toMatch(/whole band/);
  });

  it("says good over the whole band only without dips", () => {
    expect(coherenceWords({ coherence_ok: true, low_coherence_bands_hz: [] })).toBe("Good over the whole band (0.90 or above)");
  });

  it("says too low when the check failed, and not checked when there was none", () => {
    expect(coherenceWords({ coherence_ok: false, low_coherence_bands_hz: [[2, 4]] })).toMatch(/^Too low/);
    expect(coherenceWords({ coherence_ok: null })).toBe("Not checked");
  });
});

describe("fileName", () => {
  it("keeps the controller's folders off the screen", () => {
    expect(fileName("/var/lib/genu/characterization/torque-2026.json")).toBe("torque-2026.json");
    expect(fileName("C:\\genu\\t.json")).toBe("t.json");
  });
});
