import { describe, expect, it } from "vitest";
import { messageOf, toApiError } from "./errors";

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
      first_name: "Field required.",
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
