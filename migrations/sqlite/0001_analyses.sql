-- Analyses: the durable job queue and the results store in one table.
-- Portable SQL (SQLite now, PostgreSQL later): times are INTEGER unix
-- milliseconds, booleans INTEGER 0/1, JSON documents TEXT.
CREATE TABLE analyses (
    id               TEXT PRIMARY KEY,          -- UUIDv7: sorts by creation time
    kind             TEXT NOT NULL,             -- 'area_table' | 'study'
    status           TEXT NOT NULL CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'canceled')),
    input            TEXT NOT NULL,             -- {"areas": ..., "options": ...}
    created_ms       INTEGER NOT NULL,
    updated_ms       INTEGER NOT NULL,
    started_ms       INTEGER,
    finished_ms      INTEGER,
    attempts         INTEGER NOT NULL DEFAULT 0,
    max_attempts     INTEGER NOT NULL,
    lease_owner      TEXT,
    lease_expires_ms INTEGER,
    cancel_requested INTEGER NOT NULL DEFAULT 0,
    progress         REAL NOT NULL DEFAULT 0,
    stage            TEXT,
    error            TEXT,                      -- problem+json object
    -- Results, queryable:
    result_status    TEXT,
    alpha_opt        REAL,
    alpha_min        REAL,
    alpha_max        REAL,
    mse              REAL,
    mean_flow        REAL,
    kotin            INTEGER,
    result           TEXT                       -- the engine's full result JSON (curves included)
);

CREATE INDEX analyses_status_id ON analyses (status, id);
CREATE INDEX analyses_lease ON analyses (status, lease_expires_ms);
