import { useEffect, type ReactNode } from "react";
import { AuthProvider, useAuth } from "./auth";
import { EmergencyStop } from "./components/EmergencyStop";
import { DeviceBadge } from "./components/DeviceBadge";
import { LiveProvider } from "./live/LiveContext";
import { AdminScreen } from "./screens/AdminScreen";
import { DeviceScreen } from "./screens/DeviceScreen";
import { EngineeringScreen } from "./screens/EngineeringScreen";
import { LiveScreen } from "./screens/LiveScreen";
import { PatientForm } from "./screens/PatientForm";
import { PatientPage } from "./screens/PatientPage";
import { PatientsScreen } from "./screens/PatientsScreen";
import { ScheduleScreen } from "./screens/ScheduleScreen";
import { SessionReview } from "./screens/SessionReview";
import { ChangePassword, SignIn } from "./screens/SignIn";
import { TraineeScreen } from "./screens/TraineeScreen";
import { match, navigate, usePath } from "./util/router";

export function App() {
  return (
    <AuthProvider>
      <Gate />
    </AuthProvider>
  );
}

function Gate() {
  const { user, checking } = useAuth();
  if (checking) return <p className="muted center">Loading…</p>;
  if (!user) return <SignIn />;
  if (user.must_change_password) return <ChangePassword />;
  return (
    <LiveProvider>
      <Shell />
    </LiveProvider>
  );
}

interface NavItem {
  path: string;
  label: string;
  show: boolean;
}

function Shell() {
  const { user, signOut } = useAuth();
  const path = usePath();
  const role = user?.role;
  // Administrators manage accounts only; patients and the device belong to care roles.
  const care = role === "clinician" || role === "trainee";
  const nav: NavItem[] = [
    { path: "/patients", label: "Patients", show: care },
    { path: "/live", label: "Live session", show: care },
    { path: "/device", label: "Device", show: true },
    { path: "/engineering", label: "Tests", show: care },
    { path: "/trainee", label: "Trainee", show: care },
    { path: "/admin", label: "Accounts", show: role === "admin" },
  ];
  useEffect(() => {
    if (role === "admin" && !window.location.hash.startsWith("#/admin") && !window.location.hash.startsWith("#/device")) navigate("/admin");
  }, [role]);
  return (
    <div className="shell">
      <a className="skip-link" href="#main" onClick={(e) => { e.preventDefault(); document.getElementById("main")?.focus(); }}>
        Skip to content
      </a>
      <header className="topbar">
        <a className="brand" href={role === "admin" ? "#/admin" : "#/patients"} aria-label="Genu home">
          Genu
        </a>
        <nav aria-label="Main">
          {nav
            .filter((n) => n.show)
            .map((n) => (
              <a key={n.path} href={`#${n.path}`} className={path.startsWith(n.path) ? "active" : ""} aria-current={path.startsWith(n.path) ? "page" : undefined}>
                {n.label}
              </a>
            ))}
        </nav>
        <DeviceBadge />
        <div className="user">
          <span>
            {user?.display_name} <span className="muted">({role})</span>
          </span>
          <button type="button" className="btn btn-small" onClick={() => void signOut()}>
            Sign out
          </button>
        </div>
        <EmergencyStop />
      </header>
      <main id="main" tabIndex={-1}>
        {route(path)}
      </main>
    </div>
  );
}

function route(fullPath: string): ReactNode {
  const path = fullPath.split("?")[0]!;
  let m: Record<string, string> | null;
  if (path === "/patients") return <PatientsScreen />;
  if (path === "/patients/new") return <PatientForm />;
  if ((m = match("/patients/:id/edit", path))) return <PatientForm patientId={Number(m.id)} />;
  if ((m = match("/patients/:id/schedules/new", path))) return <ScheduleScreen patientId={Number(m.id)} />;
  if ((m = match("/patients/:id", path))) return <PatientPage patientId={Number(m.id)} />;
  if ((m = match("/schedules/:id", path))) return <ScheduleScreen scheduleId={Number(m.id)} />;
  if (path === "/live") return <LiveScreen />;
  if ((m = match("/sessions/:id/live", path))) return <LiveScreen sessionId={Number(m.id)} />;
  if ((m = match("/sessions/:id", path))) return <SessionReview sessionId={Number(m.id)} />;
  if (path === "/device") return <DeviceScreen />;
  if (path === "/engineering") return <EngineeringScreen />;
  if (path === "/trainee") return <TraineeScreen />;
  if (path === "/admin") return <AdminScreen />;
  return (
    <section>
      <h1>Page not found</h1>
      <p>
        <a href="#/patients">Back to patients</a>
      </p>
    </section>
  );
}
