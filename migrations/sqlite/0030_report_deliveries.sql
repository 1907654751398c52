-- The reports outbox: one row per finished study analysis and configured
-- destination, created in the transaction that records the analysis'
-- success. A sender claims a due row with a lease (state 'sending'); a row
-- whose sender died is taken back when the lease expires, so a delivery in
-- flight at a crash is retried, not lost.
CREATE TABLE report_deliveries (
    id               TEXT PRIMARY KEY,          -- UUIDv7
    analysis_id      TEXT NOT NULL REFERENCES analyses (id) ON DELETE CASCADE,
    destination      TEXT NOT NULL,             -- the configured destination's name
    state            TEXT NOT NULL CHECK (state IN ('pending', 'sending', 'delivered', 'failed')),
    attempts         INTEGER NOT NULL DEFAULT 0,
    max_attempts     INTEGER NOT NULL,
    next_attempt_ms  INTEGER NOT NULL,
    lease_owner      TEXT,
    lease_expires_ms INTEGER,
    last_error       TEXT,
    created_ms       INTEGER NOT NULL,
    updated_ms       INTEGER NOT NULL,
    delivered_ms     INTEGER,
    UNIQUE (analysis_id, destination)
);
CREATE INDEX report_deliveries_due ON report_deliveries (state, next_attempt_ms);
