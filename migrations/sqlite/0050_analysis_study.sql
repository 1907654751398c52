-- The analysed study's UID as a column (it was read out of the input's
-- JSON on every query): the same in both backends, and indexable.
ALTER TABLE analyses ADD COLUMN study_uid TEXT;
UPDATE analyses SET study_uid = json_extract(input, '$.study_uid') WHERE kind = 'study';
CREATE INDEX analyses_by_study ON analyses (study_uid);
-- The digest again, on analyses queued unless the same was active (not on
-- those posted with allow_duplicate): PostgreSQL keeps it unique among the
-- active ones; SQLite, whose writers queue, needs no index.
ALTER TABLE analyses ADD COLUMN dedupe_key TEXT;
