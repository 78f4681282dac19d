import { cleanup, render, screen } from "@testing-library/react";
import { afterEach, describe, expect, it } from "vitest";
import { Field } from "./ui";

afterEach(cleanup);

describe("Field", () => {
  it("labels its input with the unit and ties the error to it", () => {
    render(
      <Field label="Torque limit" unit="N·m" error="Must be at most 15 N·m.">
        {(id, describedBy) => <input id={id} aria-describedby={describedBy} />}
      </Field>,
    );
    const input = screen.getByLabelText(/Torque limit/);
    expect(screen.getByText("(N·m)")).toBeTruthy();
    const err = screen.getByRole("alert");
    expect(err.textContent).toBe("Must be at most 15 N·m.");
    expect(input.getAttribute("aria-describedby")).toBe(err.id);
  });
});
