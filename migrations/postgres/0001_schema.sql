-- The whole schema for PostgreSQL, the same tables and columns as the
-- SQLite migrations reach (migrations/sqlite): times BIGINT unix
-- milliseconds, flags BIGINT 0/1, JSON documents TEXT, reals DOUBLE
-- PRECISION, so that one set of queries serves both.

-- Analyses: the durable job queue and the results store in one table.
CREATE TABLE analyses (
    id               TEXT PRIMARY KEY,          -- UUIDv7: sorts by creation time
    kind             TEXT NOT NULL,             -- 'area_table' | 'study'
    status           TEXT NOT NULL CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'canceled')),
    input            TEXT NOT NULL,
    created_ms       BIGINT NOT NULL,
    updated_ms       BIGINT NOT NULL,
    started_ms       BIGINT,
    finished_ms      BIGINT,
    attempts         BIGINT NOT NULL DEFAULT 0,
    max_attempts     BIGINT NOT NULL,
    lease_owner      TEXT,
    lease_expires_ms BIGINT,
    cancel_requested BIGINT NOT NULL DEFAULT 0,
    progress         DOUBLE PRECISION NOT NULL DEFAULT 0,
    stage            TEXT,
    error            TEXT,
    result_status    TEXT,
    alpha_opt        DOUBLE PRECISION,
    alpha_min        DOUBLE PRECISION,
    alpha_max        DOUBLE PRECISION,
    mse              DOUBLE PRECISION,
    mean_flow        DOUBLE PRECISION,
    kotin            BIGINT,
    result           TEXT,
    stale_ms         BIGINT,
    stale_reason     TEXT,
    verdict          TEXT,
    input_digest     TEXT,
    study_uid        TEXT,                      -- the analysed study (study analyses)
    dedupe_key       TEXT                       -- input_digest, unless posted with allow_duplicate
);
CREATE INDEX analyses_status_id ON analyses (status, id);
CREATE INDEX analyses_lease ON analyses (status, lease_expires_ms);
CREATE INDEX analyses_active_digest ON analyses (input_digest)
    WHERE status IN ('queued', 'running');
-- SQLite serialises writers; PostgreSQL does not: two servers posting the
-- same analysis at once queue one job, by this index.
CREATE UNIQUE INDEX analyses_active_dedupe ON analyses (dedupe_key)
    WHERE status IN ('queued', 'running');
CREATE INDEX analyses_by_study ON analyses (study_uid);

-- Stored DICOM instances: one file each under <data dir>/instances, named
-- by the SHA-256 of its bytes, indexed here.
CREATE TABLE instances (
    sop_instance_uid         TEXT PRIMARY KEY,
    study_uid                TEXT NOT NULL,
    series_uid               TEXT NOT NULL,
    patient_id               TEXT,
    sop_class_uid            TEXT NOT NULL,
    transfer_syntax          TEXT NOT NULL,
    modality                 TEXT,
    frames                   BIGINT NOT NULL,
    phase_percent            DOUBLE PRECISION,
    trigger_time_ms          DOUBLE PRECISION,
    slice_position_mm        DOUBLE PRECISION,
    sha256                   TEXT NOT NULL UNIQUE,
    size_bytes               BIGINT NOT NULL,
    meta                     TEXT NOT NULL,
    received_ms              BIGINT NOT NULL,
    patient_name             TEXT,
    patient_birth_date       TEXT,
    patient_sex              TEXT,
    study_date               TEXT,
    study_time               TEXT,
    accession_number         TEXT,
    study_id                 TEXT,
    study_description        TEXT,
    referring_physician_name TEXT,
    series_number            BIGINT,
    series_description       TEXT,
    instance_number          BIGINT,
    temporal_positions       BIGINT,
    cardiac_images           BIGINT,
    header                   TEXT
);
CREATE INDEX instances_by_study ON instances (study_uid, series_uid);
CREATE INDEX instances_by_series ON instances (series_uid);
CREATE INDEX instances_by_patient ON instances (patient_id);
CREATE INDEX instances_by_accession ON instances (accession_number);
CREATE INDEX instances_by_study_date ON instances (study_date);

-- One row per study: when it last changed, and its automatic analysis.
CREATE TABLE studies (
    study_uid        TEXT PRIMARY KEY,
    created_ms       BIGINT NOT NULL,
    updated_ms       BIGINT NOT NULL,
    auto_checked_ms  BIGINT,
    auto_analysis_id TEXT
);

-- The reports outbox.
CREATE TABLE report_deliveries (
    id               TEXT PRIMARY KEY,
    analysis_id      TEXT NOT NULL REFERENCES analyses (id) ON DELETE CASCADE,
    destination      TEXT NOT NULL,
    state            TEXT NOT NULL CHECK (state IN ('pending', 'sending', 'delivered', 'failed')),
    attempts         BIGINT NOT NULL DEFAULT 0,
    max_attempts     BIGINT NOT NULL,
    next_attempt_ms  BIGINT NOT NULL,
    lease_owner      TEXT,
    lease_expires_ms BIGINT,
    last_error       TEXT,
    created_ms       BIGINT NOT NULL,
    updated_ms       BIGINT NOT NULL,
    delivered_ms     BIGINT,
    UNIQUE (analysis_id, destination)
);
CREATE INDEX report_deliveries_due ON report_deliveries (state, next_attempt_ms);
