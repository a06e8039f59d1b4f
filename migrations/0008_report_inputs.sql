-- 0007: the report is rendered on its first request, not in the job. The
-- job stores the figures the report needs (report.inputs: one .npz blob);
-- the HTML rendered from them is then cached in results.report_sha256.
ALTER TABLE results ADD COLUMN report_inputs_sha256 TEXT REFERENCES blobs (sha256);
