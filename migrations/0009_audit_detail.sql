-- The arguments of a controller command beside its audit record (numbers and enumerations only,
-- never free text or secrets: backend/controller_session.py audit_arguments). NULL for every other
-- record; the hash chain covers it when present (backend/audit_chain.py).
ALTER TABLE audit_log ADD COLUMN detail_json TEXT;
