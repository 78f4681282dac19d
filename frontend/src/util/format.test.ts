// @vitest-environment node
import { describe, expect, it } from "vitest";
import { fmt, sessionStateWords } from "./format";

describe("fmt", () => {
  it("shows a value that rounds to zero as 0, never -0", () => {
    expect(fmt(-0.001, "N·m", 2)).toBe("0.00 N·m");
    expect(fmt(-0.04, "°")).toBe("0.0°");
    expect(fmt(-0.06, "°")).toBe("-0.1°");
    expect(fmt(-12.5, "N·m")).toBe("-12.5 N·m");
  });
});

describe("sessionStateWords", () => {
  it("says how a session stands in a therapist's words, never the stored state", () => {
    expect(sessionStateWords({ state: "stopped" })).toBe("Finished");
    expect(sessionStateWords({ state: "aborted", recording_complete: true })).toBe("Ended by STOP");
    expect(sessionStateWords({ state: "aborted", recording_complete: false })).toBe("Ended early");
    expect(sessionStateWords({ state: "no_such_state" })).toBe("Unknown");
  });
});
