-- 0004: acceptance profiles (versioned job config defaults a station's
-- jobs are judged by) and the default profile a station key may be bound to.

-- one row per version; a change is a new row with the next version, so old
-- versions stay readable (a job records the version it used)
CREATE TABLE profiles (
    name         TEXT NOT NULL,
    version      INTEGER NOT NULL CHECK (version >= 1),
    config       TEXT NOT NULL,          -- JSON: the profile's config keys (validated as a job config)
    description  TEXT NOT NULL DEFAULT '',
    created_by   TEXT,                   -- api key id that created it (NULL: the CLI / auth off)
    created_at   REAL NOT NULL,
    PRIMARY KEY (name, version)
);

-- the profile a station key's jobs use when their config names none
-- ('NAME' = its newest version at submit time, or 'NAME@N')
ALTER TABLE api_keys ADD COLUMN profile TEXT;
