-- Automatic analysis of studies that have been stable for a while: when a
-- study was last looked at (its updated_ms then), and the job it got.
ALTER TABLE studies ADD COLUMN auto_checked_ms INTEGER;
ALTER TABLE studies ADD COLUMN auto_analysis_id TEXT;
