-- Results are stored without TOAST compression: pglz on a multi-megabyte
-- JSON result cost a worker about 0.15 s of CPU per analysis (a fine 20 x
-- 101 analysis: 0.39 s per job against 0.23 s uncompressed, measured with
-- bench/cluster.sh), more than the analysis itself. SQLite does not
-- compress them either.
ALTER TABLE analyses ALTER COLUMN result SET STORAGE EXTERNAL;
