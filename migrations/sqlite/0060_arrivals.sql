-- A transfer under way on some server (upload, STOW-RS request, DIMSE
-- association) holds the study: the holder (a server's id) stamps until
-- when, every few seconds, and clears its stamp when the transfer ends; a
-- stamp its holder no longer renews (the server stopped) expires. Other
-- servers on the same store read it.
ALTER TABLE studies ADD COLUMN arriving_until_ms INTEGER;
ALTER TABLE studies ADD COLUMN arriving_by TEXT;
