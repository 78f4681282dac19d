import { describe, expect, it } from "vitest";
import { torqueFeelWarning } from "./torqueFeel";

describe("torqueFeelWarning", () => {
  it("warns of the stopped orthosis holding against a moving leg, with the torque it measures", () => {
    const w = torqueFeelWarning({ stopped: true, mode: "variable_impedance", torqueNm: [2, -13.75, 4] });
    expect(w).toContain("13.8 N·m");
    expect(w).toMatch(/stand still/);
  });

  it("tells what transparent mode still feels like", () => {
    expect(torqueFeelWarning({ stopped: false, mode: "transparent", torqueNm: [7.9, -8.1] })).toContain("up to 8.1 N·m");
  });

  it("stays quiet below what a patient feels, in an impedance mode, and without data", () => {
    expect(torqueFeelWarning({ stopped: true, mode: "transparent", torqueNm: [1.2, -2.9] })).toBe("");
    expect(torqueFeelWarning({ stopped: false, mode: "variable_impedance", torqueNm: [9] })).toBe("");
    expect(torqueFeelWarning({ stopped: true, mode: "", torqueNm: [Number.NaN] })).toBe("");
  });
});
