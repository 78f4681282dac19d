// @vitest-environment node
import { describe, expect, it } from "vitest";
import { messageOf, toApiError } from "./errors";

describe("plainMessage", () => {
  it("puts the validator's wording in a clinician's words, never showing it", () => {
    const cases: [string, string][] = [
      ["String should have at least 1 character", "Please fill this in."],
      ["Input should be a valid date or datetime, input is too short", "Enter a date (day, month and year)."],
      ["Input should be less than or equal to 15", "Must be at most 15."],
      ["Input should be greater than 0", "Must be more than 0."],
      ["Input should be 'female', 'male' or 'other'", "Choose one of the offered values."],
    ];
    for (const [msg, plain] of cases) {
      const e = toApiError(422, { detail: [{ loc: ["body", "x"], msg, type: "t" }] });
      expect(e.fieldErrors.x).toBe(plain);
      expect(e.fieldErrors.x).not.toMatch(/should|Input/);
    }
  });
});

describe("toApiError", () => {
  it("maps FastAPI 422 details to fields", () => {
    const e = toApiError(422, {
      detail: [
        { loc: ["body", "phases", 1, "stiffness_nm_per_rad"], msg: "Value error, stiffness_nm_per_rad must be ≤ 200 N·m/rad", type: "value_error" },
        { loc: ["body", "first_name"], msg: "Field required", type: "missing" },
      ],
    });
    expect(e.fieldErrors).toEqual({
      "phases.1.stiffness_nm_per_rad": "Stiffness nm per rad must be ≤ 200 N·m/rad.",
      first_name: "Please fill this in.",
    });
    expect(e.message).toBe("Some fields need attention.");
  });

  it("never shows a raw dump", () => {
    expect(toApiError(500, { detail: "Traceback (most recent call last): ..." }).message).toMatch(/server had a problem/);
    expect(toApiError(502, "<html>bad gateway</html>").message).toMatch(/server had a problem/);
    expect(toApiError(429, null).message).toMatch(/Too many attempts/);
    expect(toApiError(409, { detail: "a session is already running" }).message).toBe("A session is already running.");
    expect(messageOf(new TypeError("Failed to fetch"))).toMatch(/cannot reach/);
  });
});
