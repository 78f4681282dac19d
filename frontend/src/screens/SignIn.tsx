import { useState, type FormEvent } from "react";
import { ApiError, messageOf } from "../api/errors";
import { useAuth } from "../auth";
import { Field, Notice } from "../components/ui";

export function SignIn() {
  const { signIn } = useAuth();
  const [username, setUsername] = useState("");
  const [password, setPassword] = useState("");
  const [error, setError] = useState("");
  const [busy, setBusy] = useState(false);

  async function submit(e: FormEvent) {
    e.preventDefault();
    setBusy(true);
    setError("");
    try {
      await signIn(username.trim(), password);
    } catch (err) {
      setError(err instanceof ApiError && err.status === 401 ? "Wrong user name or password." : messageOf(err));
    } finally {
      setBusy(false);
    }
  }

  return (
    <main className="signin">
      <form className="card signin-card" onSubmit={(e) => void submit(e)} aria-labelledby="signin-title">
        <div className="brand brand-large">Genu</div>
        <h1 id="signin-title">Sign in to the therapy console</h1>
        {error ? <Notice>{error}</Notice> : null}
        <Field label="User name">
          {(id) => <input id={id} name="username" autoComplete="username" value={username} onChange={(e) => setUsername(e.target.value)} required autoFocus />}
        </Field>
        <Field label="Password">
          {(id) => (
            <input id={id} name="password" type="password" autoComplete="current-password" value={password} onChange={(e) => setPassword(e.target.value)} required />
          )}
        </Field>
        <button className="btn btn-primary btn-block" type="submit" disabled={busy}>
          {busy ? "Signing in…" : "Sign in"}
        </button>
      </form>
    </main>
  );
}

/** A one-time password (set by an admin or printed by the demo) is replaced before anything else. */
export function ChangePassword() {
  const { user, changePassword, signOut } = useAuth();
  const [current, setCurrent] = useState("");
  const [next, setNext] = useState("");
  const [again, setAgain] = useState("");
  const [error, setError] = useState("");
  const [busy, setBusy] = useState(false);

  async function submit(e: FormEvent) {
    e.preventDefault();
    if (next !== again) {
      setError("The two new passwords differ.");
      return;
    }
    setBusy(true);
    setError("");
    try {
      await changePassword(current, next);
    } catch (err) {
      if (err instanceof ApiError && err.status === 401) setError("The current password is wrong.");
      else if (err instanceof ApiError && Object.keys(err.fieldErrors).length) setError(Object.values(err.fieldErrors).join(" "));
      else setError(messageOf(err));
    } finally {
      setBusy(false);
    }
  }

  return (
    <main className="signin">
      <form className="card signin-card" onSubmit={(e) => void submit(e)} aria-labelledby="password-title">
        <div className="brand brand-large">Genu</div>
        <h1 id="password-title">Choose your own password</h1>
        <p className="muted">
          {user?.display_name}, your password was set for you and works once: choose one only you know (at least 10
          characters, not easy to guess).
        </p>
        {error ? <Notice>{error}</Notice> : null}
        <Field label="Current password">
          {(id) => <input id={id} name="current-password" type="password" autoComplete="current-password" value={current} onChange={(e) => setCurrent(e.target.value)} required autoFocus />}
        </Field>
        <Field label="New password">
          {(id) => <input id={id} name="new-password" type="password" autoComplete="new-password" minLength={10} value={next} onChange={(e) => setNext(e.target.value)} required />}
        </Field>
        <Field label="New password again">
          {(id) => <input id={id} name="new-password-again" type="password" autoComplete="new-password" minLength={10} value={again} onChange={(e) => setAgain(e.target.value)} required />}
        </Field>
        <button className="btn btn-primary btn-block" type="submit" disabled={busy}>
          {busy ? "Saving…" : "Save and continue"}
        </button>
        <button className="btn btn-block" type="button" onClick={() => void signOut()}>
          Sign out
        </button>
      </form>
    </main>
  );
}
