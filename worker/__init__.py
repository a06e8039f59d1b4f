"""Worker processes: claim jobs from the store, run the calib pipeline,
write results (loop, runner, lease, supervisor)."""
