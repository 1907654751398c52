-- Stored DICOM instances: one file each under <data dir>/instances, named by
-- the SHA-256 of its bytes, indexed here. `meta` holds the per-frame
-- geometry and timing (imaging::InstanceMeta as JSON); the columns are what
-- queries need.
CREATE TABLE instances (
    sop_instance_uid    TEXT PRIMARY KEY,
    study_uid           TEXT NOT NULL,
    series_uid          TEXT NOT NULL,
    patient_id          TEXT,                  -- never logged, never served by /v1
    sop_class_uid       TEXT NOT NULL,
    transfer_syntax     TEXT NOT NULL,
    modality            TEXT,
    frames              INTEGER NOT NULL,
    phase_percent       REAL,                  -- first frame's Nominal Percentage of Cardiac Phase
    trigger_time_ms     REAL,
    slice_position_mm   REAL,                  -- first frame's z (patient), for queries
    sha256              TEXT NOT NULL UNIQUE,
    size_bytes          INTEGER NOT NULL,
    meta                TEXT NOT NULL,
    received_ms         INTEGER NOT NULL
);
CREATE INDEX instances_by_study ON instances (study_uid, series_uid);

-- One row per study: when it last changed (for "analyse once stable").
CREATE TABLE studies (
    study_uid   TEXT PRIMARY KEY,
    created_ms  INTEGER NOT NULL,
    updated_ms  INTEGER NOT NULL
);
