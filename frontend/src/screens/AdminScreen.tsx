import { useState, type FormEvent } from "react";
import { api, call } from "../api/client";
import { ApiError, messageOf } from "../api/errors";
import type { Account, Role } from "../api/types";
import { Field, FormErrors, Loading, Notice } from "../components/ui";
import { useAsync } from "../util/useAsync";

const ROLES: Role[] = ["admin", "clinician", "trainee"];

export function AdminScreen() {
  const accounts = useAsync(() => call(api.GET("/api/accounts")), []);
  const [form, setForm] = useState({ username: "", display_name: "", role: "clinician" as Role, password: "" });
  const [errors, setErrors] = useState<Record<string, string>>({});
  const [error, setError] = useState("");
  const [msg, setMsg] = useState("");

  async function create(e: FormEvent) {
    e.preventDefault();
    setErrors({});
    setError("");
    try {
      const a = await call(api.POST("/api/accounts", { body: form }));
      setMsg(`Account “${a.username}” created.`);
      setForm({ username: "", display_name: "", role: "clinician", password: "" });
      accounts.reload();
    } catch (err) {
      if (err instanceof ApiError) setErrors(err.fieldErrors);
      setError(messageOf(err));
    }
  }

  async function patch(a: Account, body: { role?: Role; active?: boolean }) {
    setError("");
    try {
      await call(api.PATCH("/api/accounts/{account_id}", { params: { path: { account_id: a.id } }, body }));
      accounts.reload();
    } catch (err) {
      setError(messageOf(err));
    }
  }

  return (
    <section aria-labelledby="adm-title">
      <div className="page-head">
        <h1 id="adm-title">Accounts</h1>
      </div>
      <FormErrors message={error} errors={errors} shown={["username", "display_name", "role", "password"]} />
      {msg ? <Notice kind="ok">{msg}</Notice> : null}
      <div className="card">
        {accounts.loading && !accounts.data ? <Loading /> : null}
        <table className="table">
          <thead>
            <tr>
              <th scope="col">User name</th>
              <th scope="col">Name</th>
              <th scope="col">Role</th>
              <th scope="col">Active</th>
            </tr>
          </thead>
          <tbody>
            {accounts.data?.map((a) => (
              <tr key={a.id} className={a.active ? "" : "deleted"}>
                <td>{a.username}</td>
                <td>{a.display_name}</td>
                <td>
                  <select aria-label={`Role of ${a.username}`} value={a.role} onChange={(e) => void patch(a, { role: e.target.value as Role })}>
                    {ROLES.map((r) => (
                      <option key={r} value={r}>
                        {r}
                      </option>
                    ))}
                  </select>
                </td>
                <td>
                  <label className="check">
                    <input type="checkbox" checked={a.active} onChange={(e) => void patch(a, { active: e.target.checked })} />
                    <span className="sr-only">Active</span>
                  </label>
                </td>
              </tr>
            ))}
          </tbody>
        </table>
      </div>
      <form className="card form-grid" onSubmit={(e) => void create(e)} noValidate>
        <fieldset>
          <legend>New account</legend>
          <Field label="User name" error={errors.username}>
            {(id) => <input id={id} value={form.username} onChange={(e) => setForm({ ...form, username: e.target.value })} />}
          </Field>
          <Field label="Display name" error={errors.display_name}>
            {(id) => <input id={id} value={form.display_name} onChange={(e) => setForm({ ...form, display_name: e.target.value })} />}
          </Field>
          <Field label="Role" error={errors.role}>
            {(id) => (
              <select id={id} value={form.role} onChange={(e) => setForm({ ...form, role: e.target.value as Role })}>
                {ROLES.map((r) => (
                  <option key={r} value={r}>
                    {r}
                  </option>
                ))}
              </select>
            )}
          </Field>
          <Field label="Initial password" error={errors.password}>
            {(id) => <input id={id} type="password" autoComplete="new-password" value={form.password} onChange={(e) => setForm({ ...form, password: e.target.value })} />}
          </Field>
        </fieldset>
        <div className="actions">
          <button type="submit" className="btn btn-primary">
            Create account
          </button>
        </div>
      </form>
    </section>
  );
}
