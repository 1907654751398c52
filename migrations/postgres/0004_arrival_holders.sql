-- A transfer's stamp, one row per server holding the study, so that two
-- servers receiving the same study at once each keep their own hold and
-- the first to finish cannot end the other's. A row its server no longer
-- renews expires (`until_ms`).
CREATE TABLE arrivals (
    study_uid TEXT NOT NULL,
    holder TEXT NOT NULL,
    until_ms BIGINT NOT NULL,
    PRIMARY KEY (study_uid, holder)
);
ALTER TABLE studies DROP COLUMN arriving_until_ms;
ALTER TABLE studies DROP COLUMN arriving_by;
