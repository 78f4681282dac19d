import { cleanup, fireEvent, render, screen } from "@testing-library/react";
import { afterEach, describe, expect, it, vi } from "vitest";
import { ConfirmDialog, Field } from "./ui";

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

describe("ConfirmDialog", () => {
  it("is cancelled by Escape and never confirmed by it", () => {
    const onCancel = vi.fn();
    const onConfirm = vi.fn();
    render(
      <ConfirmDialog open title="Finish the session?" confirmLabel="Finish session" onCancel={onCancel} onConfirm={onConfirm}>
        <p>Sure?</p>
      </ConfirmDialog>,
    );
    fireEvent.keyDown(window, { key: "Escape" });
    expect(onCancel).toHaveBeenCalledTimes(1);
    expect(onConfirm).not.toHaveBeenCalled();
  });

  it("listens to no key while closed", () => {
    const onCancel = vi.fn();
    render(
      <ConfirmDialog open={false} title="Finish the session?" confirmLabel="Finish session" onCancel={onCancel} onConfirm={() => {}}>
        <p>Sure?</p>
      </ConfirmDialog>,
    );
    fireEvent.keyDown(window, { key: "Escape" });
    expect(onCancel).not.toHaveBeenCalled();
  });
});
