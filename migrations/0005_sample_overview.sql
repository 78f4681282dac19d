-- Genu schema, version 5: a per-block overview of the chart channels (min and max of each), written
-- with every block, so that a chart of a whole session reads one small row per block instead of
-- decoding every stored sample (see backend/sample_store.py, backend/chart_samples.py). Keyed like the
-- block it summarises when it was written; blocks merged later (sample_store.compact) keep their rows.
-- Level 0: a row per block as written; level 1: a row per 1000 sequence numbers, added when the
-- recording ends, so that a whole-session chart aggregates a tenth as many rows.
CREATE TABLE sample_overview (
    session_id INTEGER NOT NULL REFERENCES sessions(id),
    level INTEGER NOT NULL CHECK (level IN (0, 1)),
    first_seq INTEGER NOT NULL,
    last_seq INTEGER NOT NULL,
    first_t_s REAL NOT NULL,
    last_t_s REAL NOT NULL,
    knee_angle_min_rad REAL,
    knee_angle_max_rad REAL,
    reference_angle_min_rad REAL,
    reference_angle_max_rad REAL,
    desired_torque_min_nm REAL,
    desired_torque_max_nm REAL,
    measured_torque_min_nm REAL,
    measured_torque_max_nm REAL,
    stiffness_min_nm_per_rad REAL,
    stiffness_max_nm_per_rad REAL,
    damping_min_nm_s_per_rad REAL,
    damping_max_nm_s_per_rad REAL,
    gait_progress_min REAL,
    gait_progress_max REAL,
    -- Text channels at the block's last sample; fault: the block's last non-empty fault.
    gait_phase TEXT NOT NULL,
    drive_state TEXT NOT NULL,
    fault TEXT NOT NULL,
    PRIMARY KEY (session_id, level, first_seq),
    CHECK (last_seq >= first_seq)
) WITHOUT ROWID;
