-- 0005: fleet figures, batches, console sessions.
-- camera_figures: key figures of each camera of each succeeded calibration
-- job, written by the worker in the transaction that stores the result
-- (store.figures); fleet queries read this table, never the result JSON.
-- Rows of jobs that succeeded before this migration are backfilled by
-- store.figures.backfill_figures when the migration is applied.

CREATE TABLE camera_figures (
    id             INTEGER PRIMARY KEY AUTOINCREMENT,  -- compact row key: statistics fetch it, not job_id
    job_id         TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    camera         INTEGER NOT NULL CHECK (camera >= 0),
    serial         TEXT,                 -- config.camera_serials[camera], NULL when none was given
    station        TEXT,                 -- the job's station
    mode           TEXT NOT NULL,        -- 'mono' | 'stereo'
    created_at     REAL NOT NULL,        -- the job's creation time (Unix s): the time of the calibration
    lensmodel      TEXT,
    width          INTEGER,              -- imager size, px
    height         INTEGER,
    fx             REAL,                 -- px
    fy             REAL,
    cx             REAL,
    cy             REAL,
    rms_px         REAL,
    mpe_px         REAL,
    verdict        TEXT CHECK (verdict IN ('pass', 'fail')),      -- this camera's
    job_verdict    TEXT CHECK (job_verdict IN ('pass', 'fail')),  -- the whole job's (list filter)
    failing_gates  TEXT NOT NULL DEFAULT '',  -- comma-separated gate names / reason codes
    baseline_m     REAL,                 -- rigs: |t| of rt_cam1_cam0
    rotation_deg   REAL,                 -- rigs: relative rotation angle
    UNIQUE (job_id, camera)
);
CREATE INDEX camera_figures_serial ON camera_figures (serial, created_at);
CREATE INDEX camera_figures_station ON camera_figures (station, created_at);
CREATE INDEX camera_figures_created ON camera_figures (created_at);
CREATE INDEX camera_figures_job_verdict ON camera_figures (job_verdict, job_id);

-- batch jobs: many re-runs chosen by a filter, or one job per folder of an archive
CREATE TABLE batches (
    id          TEXT PRIMARY KEY,        -- uuid4 hex
    kind        TEXT NOT NULL CHECK (kind IN ('rerun', 'archive')),
    station     TEXT,                    -- station of the key that made it (NULL: admin / fleet)
    request     TEXT NOT NULL,           -- JSON: the filter and config override / archive name
    created_at  REAL NOT NULL
);
CREATE INDEX batches_created ON batches (created_at, id);

CREATE TABLE batch_jobs (
    batch_id   TEXT NOT NULL REFERENCES batches (id) ON DELETE CASCADE,
    job_id     TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    position   INTEGER NOT NULL,
    source_id  TEXT,                     -- re-runs: the calibration re-solved
    label      TEXT NOT NULL DEFAULT '', -- archives: the folder (camera serial)
    PRIMARY KEY (batch_id, job_id)
);
CREATE INDEX batch_jobs_position ON batch_jobs (batch_id, position);

-- web console sign-ins: the cookie holds a signed session id; sign-out
-- (or revoking the key) ends the session on the server, not only in the browser
CREATE TABLE console_sessions (
    id          TEXT PRIMARY KEY,        -- 128 random bits, hex
    key_id      TEXT NOT NULL REFERENCES api_keys (id) ON DELETE CASCADE,
    created_at  REAL NOT NULL,
    expires_at  REAL NOT NULL,
    ended_at    REAL
);
