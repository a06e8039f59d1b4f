-- 0006: live capture sessions. A station streams frames; the accepted ones
-- are kept (as blobs) until the session is finished (they become an
-- ordinary calibration job's inputs) or abandoned / expired (rows deleted,
-- the blobs left to garbage collection).

CREATE TABLE capture_sessions (
    id           TEXT PRIMARY KEY,          -- uuid4 hex
    station      TEXT,
    mode         TEXT NOT NULL CHECK (mode IN ('mono', 'stereo')),
    config       TEXT NOT NULL,             -- CalibrationConfig JSON
    options      TEXT NOT NULL DEFAULT '{}',  -- frame-check limits JSON
    status       TEXT NOT NULL DEFAULT 'open'
                 CHECK (status IN ('open', 'finished', 'abandoned', 'expired')),
    width        INTEGER,                   -- the first frame's size
    height       INTEGER,
    frames       INTEGER NOT NULL DEFAULT 0 CHECK (frames >= 0),   -- received
    views        INTEGER NOT NULL DEFAULT 0 CHECK (views >= 0),    -- accepted
    state        TEXT,                      -- the last session state JSON
    version      INTEGER NOT NULL DEFAULT 0,  -- bumped on every change (SSE ids)
    job_id       TEXT REFERENCES jobs (id),
    created_at   REAL NOT NULL,
    updated_at   REAL NOT NULL,             -- last activity (idle expiry)
    finished_at  REAL
);
CREATE INDEX capture_sessions_status ON capture_sessions (status, updated_at);

-- accepted frames: one row per camera image, with its detected corners
CREATE TABLE capture_frames (
    session_id  TEXT NOT NULL REFERENCES capture_sessions (id) ON DELETE CASCADE,
    idx         INTEGER NOT NULL CHECK (idx >= 0),   -- accepted-view index
    camera      INTEGER NOT NULL CHECK (camera >= 0),
    name        TEXT NOT NULL,
    sha256      TEXT NOT NULL REFERENCES blobs (sha256),
    size_bytes  INTEGER NOT NULL,
    width       INTEGER NOT NULL,
    height      INTEGER NOT NULL,
    corners     TEXT NOT NULL,              -- JSON (N, 2) px, null for unseen corners
    PRIMARY KEY (session_id, idx, camera)
);
CREATE INDEX capture_frames_sha ON capture_frames (sha256);
