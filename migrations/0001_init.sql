-- 0001: jobs, their inputs, progress, results, workers.
-- Times are Unix epoch seconds (REAL), passed in by the application so the
-- SQL stays in the common subset of SQLite and PostgreSQL.

CREATE TABLE blobs (
    sha256      TEXT PRIMARY KEY,           -- hex digest; file at DATA_DIR/blobs/ab/cdef...
    size_bytes  INTEGER NOT NULL CHECK (size_bytes >= 0),
    created_at  REAL NOT NULL
);

CREATE TABLE jobs (
    id                TEXT PRIMARY KEY,     -- uuid4 hex
    status            TEXT NOT NULL DEFAULT 'queued'
                      CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    mode              TEXT NOT NULL CHECK (mode IN ('mono', 'stereo')),
    input_kind        TEXT NOT NULL CHECK (input_kind IN ('images', 'corners')),
    config            TEXT NOT NULL,        -- CalibrationConfig JSON
    station           TEXT,                 -- station id the job belongs to (issue 8 isolation)
    idempotency_scope TEXT NOT NULL DEFAULT '',  -- who owns the idempotency key (station / api key)
    idempotency_key   TEXT,
    request_sha256    TEXT,                 -- digest of the request, to answer 409 on key reuse
    attempts          INTEGER NOT NULL DEFAULT 0 CHECK (attempts >= 0),
    max_attempts      INTEGER NOT NULL DEFAULT 3 CHECK (max_attempts >= 1),
    worker_id         TEXT,
    lease_expires_at  REAL,
    progress_stage    TEXT,
    progress_done     INTEGER,
    progress_total    INTEGER,
    error_code        TEXT,
    error_message     TEXT,
    error_detail      TEXT,                 -- JSON
    created_at        REAL NOT NULL,
    updated_at        REAL NOT NULL,
    started_at        REAL,
    finished_at       REAL
);
CREATE INDEX jobs_queue ON jobs (status, created_at);
CREATE INDEX jobs_station_created ON jobs (station, created_at);
CREATE INDEX jobs_created ON jobs (created_at, id);
CREATE UNIQUE INDEX jobs_idempotency ON jobs (idempotency_scope, idempotency_key)
    WHERE idempotency_key IS NOT NULL;

-- camera serials per job (filter GET /api/v1/calibrations?camera_serial=)
CREATE TABLE job_cameras (
    job_id   TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    camera   INTEGER NOT NULL CHECK (camera >= 0),
    serial   TEXT NOT NULL,
    PRIMARY KEY (job_id, camera)
);
CREATE INDEX job_cameras_serial ON job_cameras (serial);

-- uploaded files of a job: images per camera, or one corners.vnl
CREATE TABLE job_inputs (
    job_id      TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    camera      INTEGER NOT NULL CHECK (camera >= 0),
    idx         INTEGER NOT NULL CHECK (idx >= 0),
    kind        TEXT NOT NULL CHECK (kind IN ('image', 'corners')),
    name        TEXT NOT NULL,              -- display name only, never a path
    sha256      TEXT NOT NULL REFERENCES blobs (sha256),
    size_bytes  INTEGER NOT NULL,
    width       INTEGER,
    height      INTEGER,
    PRIMARY KEY (job_id, camera, idx)
);
CREATE INDEX job_inputs_sha ON job_inputs (sha256);

-- progress history, appended (throttled) as the pipeline runs
CREATE TABLE job_progress (
    id       INTEGER PRIMARY KEY AUTOINCREMENT,
    job_id   TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    attempt  INTEGER NOT NULL,
    stage    TEXT NOT NULL,
    done     INTEGER NOT NULL,
    total    INTEGER NOT NULL,
    at       REAL NOT NULL
);
CREATE INDEX job_progress_job ON job_progress (job_id, id);

-- one result set per job (PRIMARY KEY job_id): a re-run replaces it
CREATE TABLE results (
    job_id          TEXT PRIMARY KEY REFERENCES jobs (id) ON DELETE CASCADE,
    attempt         INTEGER NOT NULL,
    document        TEXT NOT NULL,          -- the result document JSON
    report_sha256   TEXT REFERENCES blobs (sha256),
    report_error    TEXT,                   -- why there is no report, if none
    corners_sha256  TEXT REFERENCES blobs (sha256),
    created_at      REAL NOT NULL
);

CREATE TABLE result_models (
    job_id   TEXT NOT NULL REFERENCES results (job_id) ON DELETE CASCADE,
    camera   INTEGER NOT NULL CHECK (camera >= 0),
    sha256   TEXT NOT NULL REFERENCES blobs (sha256),
    PRIMARY KEY (job_id, camera)
);

-- extra HTML sections appended to the report, in position order
CREATE TABLE report_sections (
    id        INTEGER PRIMARY KEY AUTOINCREMENT,
    job_id    TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    name      TEXT NOT NULL,
    position  INTEGER NOT NULL DEFAULT 0,
    html      TEXT NOT NULL,
    created_at REAL NOT NULL,
    UNIQUE (job_id, name)
);

-- live worker processes (heartbeats), for /healthz and the kill tests
CREATE TABLE workers (
    id            TEXT PRIMARY KEY,
    pid           INTEGER NOT NULL,
    host          TEXT NOT NULL,
    started_at    REAL NOT NULL,
    heartbeat_at  REAL NOT NULL,
    current_job   TEXT,
    stopped_at    REAL
);
