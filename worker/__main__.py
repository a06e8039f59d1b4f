"""``python -m worker --data-dir D``: one worker process (what the
supervisor spawns; ``calsvc worker`` is the same loop)."""
from __future__ import annotations

import argparse
import logging
import os
from pathlib import Path

from worker.options import WorkerOptions


def run_worker(opts: WorkerOptions, *, concurrency: int = 1, max_jobs: int | None = None) -> int:
    """The worker for the data dir's database: local claim loop on SQLite,
    a procrastinate worker on PostgreSQL (``max_jobs`` is for the local loop)."""
    from store import database_url
    from store.db import dialect_of

    if dialect_of(database_url(opts.data_dir)) == "postgresql":
        import signal

        from worker.options import WAKE_SIGNAL
        from worker.queue_worker import QueueWorker

        # procrastinate hears of new jobs by LISTEN/NOTIFY; a wake signal (serve sends none on
        # PostgreSQL) must not end the process, as its default action would
        signal.signal(WAKE_SIGNAL, signal.SIG_IGN)

        return QueueWorker(opts, concurrency=concurrency).run()
    from worker.loop import Worker

    w = Worker(opts)
    w.install_signal_handlers()
    w.run(max_jobs=max_jobs)
    return w.exit_code


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m worker")
    p.add_argument("--data-dir", type=Path, default=Path(os.environ.get("CALSVC_DATA_DIR", "./var")))
    p.add_argument("--lease-seconds", type=float, default=float(os.environ.get("CALSVC_LEASE_SECONDS", 30)))
    p.add_argument("--poll-seconds", type=float, default=float(os.environ.get("CALSVC_POLL_SECONDS", 0.5)))
    p.add_argument("--parent-pid", type=int, default=None)
    p.add_argument("--detect-threads", type=int, default=None)
    p.add_argument("--max-jobs", type=int, default=None)
    p.add_argument("--max-decoded-pixels", type=int,
                   default=int(os.environ.get("CALSVC_MAX_DECODED_PIXELS", 100_000_000)))
    p.add_argument("--max-run-seconds", type=float, default=float(os.environ.get("CALSVC_MAX_RUN_SECONDS", 900)))
    p.add_argument("--stop-grace-seconds", type=float,
                   default=float(os.environ.get("CALSVC_STOP_GRACE_SECONDS", 2)))
    p.add_argument("--concurrency", type=int, default=1)
    a = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s worker[%(process)d] %(levelname)s %(message)s")
    opts = WorkerOptions(data_dir=a.data_dir, lease_seconds=a.lease_seconds, poll_seconds=a.poll_seconds,
                         reconcile_seconds=max(0.5, min(a.lease_seconds / 2, 5.0)),
                         parent_pid=a.parent_pid, detect_threads=a.detect_threads,
                         max_decoded_pixels=a.max_decoded_pixels, max_run_seconds=a.max_run_seconds,
                         stop_grace_seconds=a.stop_grace_seconds)
    return run_worker(opts, concurrency=a.concurrency, max_jobs=a.max_jobs)


if __name__ == "__main__":
    raise SystemExit(main())
