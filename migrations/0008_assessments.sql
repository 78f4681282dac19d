-- Genu schema, version 8: knee assessments of a seated patient (controller ASSESS, controller/assess/).
-- A row is made when one starts and completed with the controller's result, or its reason, when it
-- ends; protocol_json holds what was asked (kind, speeds, thresholds, the leg's gravity moment).
CREATE TABLE assessments (
    id INTEGER PRIMARY KEY,
    patient_id INTEGER NOT NULL REFERENCES patients(id),
    kind TEXT NOT NULL
        CHECK (kind IN ('range_of_motion', 'passive_stiffness', 'velocity_resistance')),
    state TEXT NOT NULL CHECK (state IN ('running', 'succeeded', 'failed')),
    message TEXT NOT NULL DEFAULT '',
    protocol_json TEXT NOT NULL,
    result_json TEXT,
    device_kind TEXT NOT NULL CHECK (device_kind IN ('simulated', 'real')),
    created_by INTEGER NOT NULL REFERENCES accounts(id),
    started_at_unix_s REAL NOT NULL,
    finished_at_unix_s REAL
);
CREATE INDEX assessments_patient ON assessments(patient_id, started_at_unix_s);
