-- DICOMweb: the attributes QIDO-RS matches on, as columns, and each
-- instance's header in the DICOM JSON model (bulk data left out), from
-- which QIDO-RS return attributes and WADO-RS metadata are served.
-- Patient attributes are served only over DICOMweb and never logged.
ALTER TABLE instances ADD COLUMN patient_name TEXT;
ALTER TABLE instances ADD COLUMN patient_birth_date TEXT;
ALTER TABLE instances ADD COLUMN patient_sex TEXT;
ALTER TABLE instances ADD COLUMN study_date TEXT;            -- YYYYMMDD
ALTER TABLE instances ADD COLUMN study_time TEXT;            -- HHMMSS.FFFFFF
ALTER TABLE instances ADD COLUMN accession_number TEXT;
ALTER TABLE instances ADD COLUMN study_id TEXT;
ALTER TABLE instances ADD COLUMN study_description TEXT;
ALTER TABLE instances ADD COLUMN referring_physician_name TEXT;
ALTER TABLE instances ADD COLUMN series_number INTEGER;
ALTER TABLE instances ADD COLUMN series_description TEXT;
ALTER TABLE instances ADD COLUMN instance_number INTEGER;
-- Counts the files declare, for study completeness:
-- Number of Temporal Positions (0020,0105), Cardiac Number of Images (0018,1090).
ALTER TABLE instances ADD COLUMN temporal_positions INTEGER;
ALTER TABLE instances ADD COLUMN cardiac_images INTEGER;
ALTER TABLE instances ADD COLUMN header TEXT;                -- DICOM JSON; NULL until indexed
CREATE INDEX instances_by_series ON instances (series_uid);
CREATE INDEX instances_by_patient ON instances (patient_id);
CREATE INDEX instances_by_accession ON instances (accession_number);
CREATE INDEX instances_by_study_date ON instances (study_date);
