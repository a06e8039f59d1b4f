"""The worker process: claim -> run -> store, until told to stop.

SIGTERM / SIGINT: stop claiming; a job in progress is interrupted and given
back to the queue (its attempt is not counted), so a restart picks it up.
SIGUSR2 (`calsvc serve` sends it to its workers when it accepts a job):
claim now instead of at the end of the idle wait; one arriving during a job
makes the next idle wait return at once.
A SIGKILLed worker loses its lease instead; any worker's reconciler then
re-queues the job (``store.jobs.reconcile_expired``).
"""
from __future__ import annotations

import logging
import os
import signal
import socket
import threading
import time
import uuid
from types import FrameType

from calib.io.images import set_max_pixels
from store import database_url, open_data_dir
from store.db import DbError, OperationalError, rollback_if_open
from store.jobs import Claim, claim_job, reconcile_expired, release_job
from store.workers import register_worker, worker_beat, worker_stopped
from worker.jobs import run_claimed_job
from worker.lease import LeaseKeeper
from worker.options import WAKE_SIGNAL, WorkerOptions
from worker.watchdog import EXIT_STUCK, JobStopped, Watchdog, job_max_run_seconds

log = logging.getLogger(__name__)


class Shutdown(BaseException):
    """Raised in the main thread by the signal handler to interrupt a job."""


class Worker:
    def __init__(self, options: WorkerOptions) -> None:
        self.options = options
        set_max_pixels(options.max_decoded_pixels)
        # OpenCV's own decoder guard, the same budget (read when it first decodes)
        os.environ["OPENCV_IO_MAX_IMAGE_PIXELS"] = str(options.max_decoded_pixels)
        self.id = f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"
        self.stopping = threading.Event()
        self._in_job = False
        self._wakeable = False  # WAKE_SIGNAL blocked and waited for in _idle
        self._idle_waiting = False
        self.exit_code = 0
        self.conn, self.blobs = open_data_dir(options.data_dir)
        self.db_url = database_url(options.data_dir)

    def install_signal_handlers(self) -> None:
        """SIGTERM / SIGINT stop; WAKE_SIGNAL wakes an idle wait. Call before
        any thread starts: threads inherit the blocked WAKE_SIGNAL, so it stays
        pending for the main thread's sigtimedwait (the no-op handler keeps a
        stray delivery from killing the process)."""
        signal.signal(signal.SIGTERM, self._on_signal)
        signal.signal(signal.SIGINT, self._on_signal)
        signal.signal(WAKE_SIGNAL, lambda signum, frame: None)
        signal.pthread_sigmask(signal.SIG_BLOCK, {WAKE_SIGNAL})
        self._wakeable = True

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        log.info("worker %s: signal %d, stopping", self.id, signum)
        self.stopping.set()
        if self._in_job or self._idle_waiting:  # idle: ends the wait (and the loop) at once
            raise Shutdown()

    def _idle(self, seconds: float) -> None:
        """Wait ``seconds``, less if woken (WAKE_SIGNAL); a stop raises Shutdown
        out of the wait (run() ends on it, as during a job)."""
        if not self._wakeable:
            self.stopping.wait(seconds)
            return
        self._idle_waiting = True
        try:
            if not self.stopping.is_set():
                signal.sigtimedwait({WAKE_SIGNAL}, seconds)
        finally:
            self._idle_waiting = False

    def run(self, max_jobs: int | None = None) -> int:
        """Loop until stopped (or ``max_jobs`` jobs ran); returns jobs run."""
        self._register()
        n = 0
        last_reconcile = 0.0
        last_beat = 0.0
        backoff = 0.0
        try:
            while not self.stopping.is_set() and (max_jobs is None or n < max_jobs):
                if self._parent_gone():
                    log.warning("worker %s: parent process gone, exiting", self.id)
                    break
                try:
                    now = time.monotonic()
                    if now - last_reconcile >= self.options.reconcile_seconds:
                        requeued, failed = reconcile_expired(self.conn)
                        if requeued or failed:
                            log.warning("reconciler: re-queued %s, failed %s", requeued, failed)
                        last_reconcile = now
                    if now - last_beat >= self.options.lease_seconds / 3:
                        worker_beat(self.conn, self.id, None)
                        last_beat = now
                    claim = claim_job(self.conn, self.id, self.options.lease_seconds)
                except OperationalError:  # e.g. locked past busy_timeout: try again later
                    log.exception("worker %s: database error; retrying", self.id)
                    self.stopping.wait(self.options.poll_seconds)
                    continue
                if claim is None:
                    self._idle(self.options.poll_seconds)
                    continue
                n += 1
                try:
                    self._run_one(claim)
                    backoff = 0.0
                except (DbError + (OSError,)):
                    # e.g. disk full / read-only: the outcome could not be recorded.
                    # Stay up and wait (a restart would only loop); the lease
                    # expires and the job is re-queued once writes work again.
                    backoff = min(60.0, max(1.0, 2 * backoff))
                    log.exception("worker %s: could not record job %s; backing off %.0f s",
                                  self.id, claim.job_id, backoff)
                    rollback_if_open(self.conn)
                    self.stopping.wait(backoff)
        except Shutdown:
            pass
        finally:
            try:
                worker_stopped(self.conn, self.id)
            finally:
                self.conn.close()
        return n

    def _register(self) -> None:
        """Register this worker, waiting (not exiting) while the database
        cannot be written: a supervisor restarting us would only loop."""
        wait = 1.0
        while not self.stopping.is_set():
            try:
                register_worker(self.conn, self.id, os.getpid())
                return
            except DbError:
                log.exception("worker %s: cannot register; retrying in %.0f s", self.id, wait)
                rollback_if_open(self.conn)
                self.stopping.wait(wait)
                wait = min(60.0, 2 * wait)

    def _run_one(self, claim: Claim) -> None:
        log.info("worker %s: job %s attempt %d", self.id, claim.job_id, claim.attempt)
        worker_beat(self.conn, self.id, claim.job_id)
        try:
            with LeaseKeeper(self.db_url, self.id, claim, self.options.lease_seconds), \
                    Watchdog(self.db_url, claim, job_max_run_seconds(claim, self.options.max_run_seconds),
                             self.options.stop_grace_seconds):
                self._in_job = True
                try:
                    outcome = run_claimed_job(self.conn, self.blobs, claim,
                                              self.options.progress_min_interval, self.options.detect_threads)
                finally:
                    self._in_job = False
            log.info("worker %s: job %s %s", self.id, claim.job_id, outcome)
        except JobStopped as stopped:
            self._in_job = False
            rollback_if_open(self.conn)
            log.warning("worker %s: job %s stopped (%s)", self.id, claim.job_id, stopped.reason)
            if stopped.reason == "timeout":  # a fresh process for the next job (the supervisor starts it)
                self.exit_code = EXIT_STUCK
                self.stopping.set()
        except Shutdown:
            self._in_job = False
            rollback_if_open(self.conn)
            released = release_job(self.conn, claim)
            log.info("worker %s: job %s interrupted, re-queued=%s", self.id, claim.job_id, released)
            raise

    def _parent_gone(self) -> bool:
        return self.options.parent_pid is not None and os.getppid() != self.options.parent_pid
