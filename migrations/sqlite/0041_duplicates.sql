-- A digest of an analysis's kind and input, so that posting the same
-- analysis again finds the one already queued or running; null for
-- analyses stored before.
ALTER TABLE analyses ADD COLUMN input_digest TEXT;
CREATE INDEX analyses_active_digest ON analyses (input_digest)
    WHERE status IN ('queued', 'running');
