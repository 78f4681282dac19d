-- Genu schema, version 2: telemetry samples, recording state and summary metrics.

-- Telemetry in blocks of consecutive samples: an Arrow IPC (zstd) record batch per block, keyed
-- (session_id, first_seq); blocks never overlap. See backend/sample_store.py for why.
CREATE TABLE sample_blocks (
    session_id INTEGER NOT NULL REFERENCES sessions(id),
    first_seq INTEGER NOT NULL,
    last_seq INTEGER NOT NULL,
    sample_count INTEGER NOT NULL,
    payload BLOB NOT NULL,
    PRIMARY KEY (session_id, first_seq),
    CHECK (last_seq >= first_seq AND sample_count = last_seq - first_seq + 1)
) WITHOUT ROWID;

ALTER TABLE sessions ADD COLUMN first_seq INTEGER;
ALTER TABLE sessions ADD COLUMN last_seq INTEGER;
ALTER TABLE sessions ADD COLUMN sample_count INTEGER NOT NULL DEFAULT 0;
-- NULL while recording; 1 complete; 0 incomplete (see incomplete_reason).
ALTER TABLE sessions ADD COLUMN recording_complete INTEGER;
ALTER TABLE sessions ADD COLUMN incomplete_reason TEXT NOT NULL DEFAULT '';

CREATE TABLE session_metrics (
    session_id INTEGER PRIMARY KEY REFERENCES sessions(id),
    metrics_json TEXT NOT NULL,
    computed_at_unix_s REAL NOT NULL
);
