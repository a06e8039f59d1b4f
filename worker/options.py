"""Worker settings (plain values, so worker/ does not depend on service/)."""
from __future__ import annotations

import signal
from dataclasses import dataclass
from pathlib import Path

# `calsvc serve` sends this to its workers when it accepts a job (worker.loop: claim now)
WAKE_SIGNAL = signal.SIGUSR2  # SIGUSR1 is the watchdog's stop signal (worker/watchdog.py)


@dataclass(frozen=True)
class WorkerOptions:
    """data_dir: the service data dir (database + blobs).
    lease_seconds: how long a claim stays valid without a heartbeat; the
        heartbeat renews it every lease_seconds / 3.
    poll_seconds: sleep between claim attempts while the queue is empty.
    reconcile_seconds: how often this worker re-queues expired leases.
    progress_min_interval: progress rows are written at most this often
        (plus on every stage change and stage end).
    parent_pid: exit when this process is gone (embedded under `calsvc serve`).
    """

    data_dir: Path
    lease_seconds: float = 30.0
    poll_seconds: float = 0.5
    reconcile_seconds: float = 2.0
    progress_min_interval: float = 0.5
    parent_pid: int | None = None
    detect_threads: int | None = None
    # pixel budget of one decoded image (width x height); see calib.io.images
    max_decoded_pixels: int = 100_000_000
    # run-time limit of one job (s), and how long a stopped job may take to
    # leave before the worker process is ended (worker.watchdog)
    max_run_seconds: float = 900.0
    stop_grace_seconds: float = 2.0
