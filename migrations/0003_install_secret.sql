-- Genu schema, version 3: per-installation secrets (the key of export pseudonyms).
CREATE TABLE install_secrets (
    name TEXT PRIMARY KEY,
    value TEXT NOT NULL
) WITHOUT ROWID;
