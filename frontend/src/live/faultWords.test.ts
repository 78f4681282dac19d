// @vitest-environment node
import { describe, expect, it } from "vitest";
import { faultWords, relatchRisk, torqueTripNm } from "./faultWords";

describe("faultWords", () => {
  it("names the torque trip of the patient's limit and the next step", () => {
    expect(torqueTripNm(10)).toBe(12);
    expect(torqueTripNm(3)).toBe(4);
    const w = faultWords("torque_limit", 10);
    expect(`${w.cause} — ${w.next}`).toBe("Knee torque passed 12 N·m — ask the patient to stand still, then Reset");
  });

  it("never shows a code or an underscore, even for a code it does not know", () => {
    for (const code of ["console_lost", "drive_emcy", "feedback_stale", "emergency_stop", "something_new"]) {
      const w = faultWords(code, 10);
      expect(`${w.cause} ${w.next}`).not.toMatch(/_|0x/);
    }
  });
});

describe("relatchRisk", () => {
  it("warns before a reset while the torque is near the trip or the knee still moves", () => {
    const still = { torqueNm: [0.5, -0.4, 0.3], kneeDeg: [10, 10.5, 10.2] };
    expect(relatchRisk("torque_limit", 10, still).warning).toBe("");
    const loaded = relatchRisk("torque_limit", 10, { torqueNm: [-13.75, -13.5], kneeDeg: [12, 12.1] });
    expect(loaded.warning).toMatch(/13\.8 N·m, close to the 12 N·m trip/);
    const walking = relatchRisk("torque_limit", 10, { torqueNm: [2, 3], kneeDeg: [5, 25, 40] });
    expect(walking.warning).toMatch(/still moving \(35°/);
    // After the console's STOP the held orthosis loaded by the walker would trip once reset ...
    expect(relatchRisk("emergency_stop", 10, { torqueNm: [-13.75], kneeDeg: [12] }).warning).toMatch(/13\.8 N·m/);
    // ... but motion alone, unloaded, is no reason for that stop to latch again.
    expect(relatchRisk("emergency_stop", 10, { torqueNm: [1], kneeDeg: [5, 40] }).warning).toBe("");
  });
});
