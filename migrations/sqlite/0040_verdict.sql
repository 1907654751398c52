-- The verdict of a finished analysis (JSON: verdict, headline, figures,
-- reasons), for the list of analyses; null for analyses stored before.
ALTER TABLE analyses ADD COLUMN verdict TEXT;
