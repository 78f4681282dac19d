-- Genu schema, version 1: accounts, patients, schedules, sessions, events, audit log.
CREATE TABLE accounts (
    id INTEGER PRIMARY KEY,
    username TEXT NOT NULL UNIQUE COLLATE NOCASE,
    display_name TEXT NOT NULL,
    role TEXT NOT NULL CHECK (role IN ('admin', 'clinician', 'trainee')),
    password_hash TEXT NOT NULL,
    active INTEGER NOT NULL DEFAULT 1,
    created_at_unix_s REAL NOT NULL
);

-- Server-side login sessions; only the SHA-256 of the cookie value is stored.
CREATE TABLE auth_sessions (
    token_sha256 TEXT PRIMARY KEY,
    account_id INTEGER NOT NULL REFERENCES accounts(id),
    csrf_token TEXT NOT NULL,
    created_at_unix_s REAL NOT NULL,
    last_seen_unix_s REAL NOT NULL
) WITHOUT ROWID;

CREATE TABLE patients (
    id INTEGER PRIMARY KEY,
    record_number TEXT NOT NULL,
    first_name TEXT NOT NULL,
    last_name TEXT NOT NULL,
    birth_date TEXT NOT NULL,
    sex TEXT NOT NULL CHECK (sex IN ('female', 'male', 'other')),
    body_mass_kg REAL NOT NULL,
    height_m REAL NOT NULL,
    treated_side TEXT NOT NULL CHECK (treated_side IN ('left', 'right')),
    diagnosis TEXT NOT NULL DEFAULT '',
    notes TEXT NOT NULL DEFAULT '',
    knee_min_deg REAL NOT NULL,
    knee_max_deg REAL NOT NULL,
    torque_limit_nm REAL NOT NULL,
    is_demo INTEGER NOT NULL DEFAULT 0,
    deleted INTEGER NOT NULL DEFAULT 0,
    created_by INTEGER NOT NULL REFERENCES accounts(id),
    created_at_unix_s REAL NOT NULL,
    updated_at_unix_s REAL NOT NULL
);
CREATE UNIQUE INDEX patients_record_number ON patients(record_number) WHERE deleted = 0;

CREATE TABLE schedules (
    id INTEGER PRIMARY KEY,
    patient_id INTEGER NOT NULL REFERENCES patients(id),
    name TEXT NOT NULL,
    created_by INTEGER NOT NULL REFERENCES accounts(id),
    created_at_unix_s REAL NOT NULL
);
CREATE INDEX schedules_patient ON schedules(patient_id);

-- A version is immutable: an edit is a new row, sessions keep the version they ran.
CREATE TABLE schedule_versions (
    id INTEGER PRIMARY KEY,
    schedule_id INTEGER NOT NULL REFERENCES schedules(id),
    version INTEGER NOT NULL,
    phases_json TEXT NOT NULL,
    created_by INTEGER NOT NULL REFERENCES accounts(id),
    created_at_unix_s REAL NOT NULL,
    UNIQUE (schedule_id, version)
);

CREATE TABLE sessions (
    id INTEGER PRIMARY KEY,
    patient_id INTEGER NOT NULL REFERENCES patients(id),
    schedule_version_id INTEGER REFERENCES schedule_versions(id),
    mode TEXT NOT NULL,
    torque_controller TEXT NOT NULL,
    device_kind TEXT NOT NULL CHECK (device_kind IN ('simulated', 'real')),
    device_serial TEXT NOT NULL,
    state TEXT NOT NULL,
    created_by INTEGER NOT NULL REFERENCES accounts(id),
    created_at_unix_s REAL NOT NULL,
    started_at_unix_s REAL,
    stopped_at_unix_s REAL
);
CREATE INDEX sessions_patient ON sessions(patient_id);

CREATE TABLE session_events (
    id INTEGER PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES sessions(id),
    at_unix_s REAL NOT NULL,
    kind TEXT NOT NULL,
    detail_json TEXT NOT NULL,
    account_id INTEGER REFERENCES accounts(id)
);
CREATE INDEX session_events_session ON session_events(session_id);

-- Append-only and hash-chained; ids and actions only, never health data.
CREATE TABLE audit_log (
    id INTEGER PRIMARY KEY,
    at_unix_s REAL NOT NULL,
    account_id INTEGER,
    action TEXT NOT NULL,
    target_type TEXT NOT NULL,
    target_id INTEGER,
    prev_sha256 TEXT NOT NULL,
    sha256 TEXT NOT NULL
);
CREATE TRIGGER audit_log_no_update BEFORE UPDATE ON audit_log
BEGIN SELECT RAISE(ABORT, 'audit_log is append-only'); END;
CREATE TRIGGER audit_log_no_delete BEFORE DELETE ON audit_log
BEGIN SELECT RAISE(ABORT, 'audit_log is append-only'); END;
