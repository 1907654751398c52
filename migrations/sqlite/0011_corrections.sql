-- Corrections (--overwrite-instances): an analysis of a study one of whose
-- instances was replaced afterwards is stale: when, and which instance.
ALTER TABLE analyses ADD COLUMN stale_ms INTEGER;
ALTER TABLE analyses ADD COLUMN stale_reason TEXT;
