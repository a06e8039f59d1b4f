-- 0007: indexes for the fleet queries. Fleet statistics (store.figures.fleet_window):
-- a window of figures rows is read from one of these indexes alone, already
-- in group order (by station, or by time for per-day groups), so the
-- statistics fetch only the numbers they need and never touch the table.
-- They replace the (station, created_at) and (created_at) indexes of 0005,
-- which are their prefixes. id is listed for databases whose indexes do
-- not carry the row key.
DROP INDEX camera_figures_station;
DROP INDEX camera_figures_created;
CREATE INDEX camera_figures_station_stats
    ON camera_figures (station, created_at, verdict, fx, fy, cx, cy, rms_px, mpe_px, failing_gates, id);
CREATE INDEX camera_figures_created_stats
    ON camera_figures (created_at, station, verdict, fx, fy, cx, cy, rms_px, mpe_px, failing_gates, id);

-- the calibrations list filtered by station and state (a verdict filter
-- implies status = 'succeeded'), newest first: without it the planner walks
-- jobs_queue (every station's jobs in that state and time range)
CREATE INDEX jobs_station_status_created ON jobs (station, status, created_at, id);
