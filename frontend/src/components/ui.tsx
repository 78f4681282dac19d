// Form fields, notices and a confirmation dialog shared by the screens.
import { useEffect, useId, useRef, type ReactNode } from "react";

export function Field(props: {
  label: string;
  unit?: string;
  error?: string | undefined;
  hint?: string;
  children: (id: string, describedBy: string | undefined) => ReactNode;
}) {
  const id = useId();
  const errId = `${id}-err`;
  return (
    <div className={`field${props.error ? " has-error" : ""}`}>
      <label htmlFor={id}>
        {props.label}
        {props.unit ? <span className="unit"> ({props.unit})</span> : null}
      </label>
      {props.children(id, props.error ? errId : undefined)}
      {props.hint && !props.error ? <div className="hint">{props.hint}</div> : null}
      {props.error ? (
        <div className="field-error" id={errId} role="alert">
          {props.error}
        </div>
      ) : null}
    </div>
  );
}

export function Notice(props: { kind?: "error" | "info" | "ok" | "warn"; children: ReactNode }) {
  const kind = props.kind ?? "error";
  return (
    <div className={`notice notice-${kind}`} role={kind === "error" ? "alert" : "status"}>
      {props.children}
    </div>
  );
}

/**
 * A confirmation dialog that never covers the STOP button: it is opened non-modal (a modal
 * <dialog> puts everything outside it, the shell's STOP included, out of reach) over a backdrop
 * that lies below the shell's header. Escape stays the emergency stop (EmergencyStop) and also
 * cancels the open dialog: it never confirms anything.
 */
export function ConfirmDialog(props: {
  open: boolean;
  title: string;
  children: ReactNode;
  confirmLabel: string;
  onConfirm: () => void;
  onCancel: () => void;
}) {
  const ref = useRef<HTMLDialogElement>(null);
  const titleId = useId();
  useEffect(() => {
    const d = ref.current;
    if (!d) return;
    if (props.open && !d.open) {
      if (typeof d.show === "function") d.show();
      else d.setAttribute("open", "");
      d.querySelector<HTMLButtonElement>("button")?.focus();
    } else if (!props.open && d.open) {
      if (typeof d.close === "function") d.close();
      else d.removeAttribute("open");
    }
  }, [props.open]);
  const { open, onCancel } = props;
  useEffect(() => {
    if (!open) return;
    const onKey = (e: KeyboardEvent) => {
      if (e.key === "Escape") onCancel();
    };
    window.addEventListener("keydown", onKey);
    return () => window.removeEventListener("keydown", onKey);
  }, [open, onCancel]);
  return (
    <>
      {props.open ? <div className="dialog-backdrop" aria-hidden="true" onClick={props.onCancel} /> : null}
      <dialog ref={ref} className="dialog" aria-labelledby={titleId} aria-modal="false">
        <h2 id={titleId}>{props.title}</h2>
        {/* Only while open: a closed dialog's text would be read twice beside the screen's own. */}
        <div className="dialog-body">{props.open ? props.children : null}</div>
        <div className="actions">
          <button type="button" className="btn" onClick={props.onCancel}>
            Cancel
          </button>
          <button type="button" className="btn btn-primary" onClick={props.onConfirm}>
            {props.confirmLabel}
          </button>
        </div>
      </dialog>
    </>
  );
}

/** The error notice of a form: the general message plus any field error the form has no field for
 * (named by its field), so no server message is ever lost. */
export function FormErrors(props: { message: string; errors: Record<string, string>; shown: readonly string[] }) {
  if (!props.message) return null;
  const extra = Object.entries(props.errors).filter(([k]) => k !== "" && !props.shown.includes(k));
  return (
    <Notice>
      {props.message}
      {extra.length > 0 ? (
        <ul className="error-list">
          {extra.map(([k, v]) => (
            <li key={k}>
              <strong>{k.replace(/_/g, " ")}</strong>: {v}
            </li>
          ))}
        </ul>
      ) : null}
    </Notice>
  );
}

export function Loading() {
  return <p className="muted">Loading…</p>;
}
