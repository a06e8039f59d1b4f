-- 0002: station API keys (issue 8). Only the sha256 of a token is stored;
-- the token itself is shown once by `calsvc keys create`.

CREATE TABLE api_keys (
    id            TEXT PRIMARY KEY,          -- short public id (shown by `keys list`, used by `keys revoke`)
    token_sha256  TEXT NOT NULL UNIQUE,      -- hex sha256 of the bearer token
    station       TEXT,                      -- the station the key acts for (NULL: an admin key for no station)
    scopes        TEXT NOT NULL,             -- comma-separated subset of submit,read,admin
    label         TEXT NOT NULL DEFAULT '',
    created_at    REAL NOT NULL,
    revoked_at    REAL
);
CREATE INDEX api_keys_station ON api_keys (station);
