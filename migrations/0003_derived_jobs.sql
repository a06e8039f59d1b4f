-- 0003: jobs derived from a stored calibration (issue 9 rerun, issue 6
-- stereo error model, issue 5 stereo self-calibration), the stereo error
-- models of a calibration, and calibration versions of a rig.

-- what a job computes; 'calibration' jobs with a parent are re-runs
ALTER TABLE jobs ADD COLUMN kind TEXT NOT NULL DEFAULT 'calibration'
    CHECK (kind IN ('calibration', 'stereo_error_model', 'selfcal'));
ALTER TABLE jobs ADD COLUMN parent_id TEXT REFERENCES jobs (id);
CREATE INDEX jobs_parent ON jobs (parent_id, created_at);

-- per derived job: its options and inline payload (never a blob, so blob
-- garbage collection needs no knowledge of this table)
CREATE TABLE derived_jobs (
    job_id          TEXT PRIMARY KEY REFERENCES jobs (id) ON DELETE CASCADE,
    parent_id       TEXT NOT NULL REFERENCES jobs (id),
    options         TEXT NOT NULL DEFAULT '{}',  -- JSON: rerun config change / error-model or selfcal options
    correspondences TEXT,                        -- selfcal: JSON [[u_l, v_l, u_r, v_r], ...] px
    input_source    TEXT NOT NULL DEFAULT 'parent'
                    CHECK (input_source IN ('parent', 'uploaded_pairs', 'correspondences'))
);

-- stereo error models (issue 6), one per stereo_error_model job, linked to
-- the calibration (version) they were computed for; the newest is current
CREATE TABLE stereo_error_models (
    job_id          TEXT PRIMARY KEY REFERENCES jobs (id) ON DELETE CASCADE,
    calibration_id  TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    document        TEXT NOT NULL,               -- build_error_model's JSON document
    created_at      REAL NOT NULL
);
CREATE INDEX stereo_error_models_calibration ON stereo_error_models (calibration_id, created_at);

-- calibration versions of a rig: version 1 is the original calibration job
-- (implicit, no row); each successful selfcal job adds the next version
-- whose models are that job's result models. Older versions are kept.
CREATE TABLE calibration_versions (
    job_id      TEXT PRIMARY KEY REFERENCES jobs (id) ON DELETE CASCADE,
    root_id     TEXT NOT NULL REFERENCES jobs (id),  -- the original calibration job
    parent_id   TEXT NOT NULL REFERENCES jobs (id),  -- the version it was derived from
    version     INTEGER NOT NULL CHECK (version >= 2),
    reason      TEXT NOT NULL,
    created_at  REAL NOT NULL,
    UNIQUE (root_id, version)
);
