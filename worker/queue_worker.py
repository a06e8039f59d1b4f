"""The worker on PostgreSQL: a procrastinate worker running one task per job
kind (``store.queue.TASKS``); each task claims its job row by id and runs
the same job bodies the local workers run (``worker.jobs``).

- Retries and stalled jobs are procrastinate's: its workers heartbeat; a
  job whose worker stopped heartbeating (SIGKILL, lost host) is found by
  ``get_stalled_jobs`` and put back with ``retry_job`` by any live worker.
  A task raising JobReleased / JobBusy is retried by the task's retry
  strategy. ``jobs.attempts`` counts claims; past ``max_attempts`` a stalled
  job fails with ``worker_lost``, as with local workers.
- SIGTERM / SIGINT: stop fetching; jobs in progress are given back
  (``release_job``: queued, attempt not counted) and end at their next
  progress write; procrastinate retries them on another worker.
- Cancellation and the run-time limit: each task runs under a
  ``worker.watchdog.Watchdog`` in job-thread mode. A cancelled job (or one
  past ``max_run_seconds``, then failed with ``timeout``) is interrupted in
  its own thread at its next Python bytecode; the subset search's pool is
  killed when no other job of the process uses it. After a timeout the
  process is replaced (a fresh one for the next job): it stops gracefully
  (other jobs given back), or, when the job's thread is stuck in native code
  past the grace period, gives the other jobs back and exits at once. The
  supervisor (``calsvc serve``) starts a new process; a ``calsvc worker``
  without one re-executes itself. A retried queue job whose row already
  failed (``timeout``) is not run again (``claim_job_by_id``: "done").
- A database outage does not end the process: the worker reconnects with
  back-off (docs/postgresql.md).
"""
from __future__ import annotations

import asyncio
import logging
import os
import signal
import socket
import sys
import threading
import uuid
from typing import Any

import procrastinate
import procrastinate.worker
from procrastinate.retry import BaseRetryStrategy, RetryDecision

from store import blob_dir, connect, database_url
from store.db import OperationalError, pg_conninfo, reserve_pool_size
from store.jobs import Claim, claim_job_by_id, job_status, release_job
from store.migrate import check_schema
from store.queue import QUEUE, TASKS
from store.workers import register_worker, worker_beat, worker_stopped
from worker.jobs import run_claimed_job
from worker.lease import LeaseKeeper
from worker.options import WorkerOptions
from worker.watchdog import EXIT_STUCK, JobStopped, Watchdog, job_max_run_seconds

log = logging.getLogger(__name__)
BACKOFF_MAX_S = 10.0
STALLED_MIN_S = 10.0


class JobReleased(Exception):
    """The job was given back at shutdown: run it again (on any worker)."""


class JobBusy(Exception):
    """The job row is held by another task whose lease has not expired yet."""


class _Retry(BaseRetryStrategy):
    """Released jobs run again at once; busy ones after a lease period."""

    def __init__(self, busy_seconds: float) -> None:
        self.busy_seconds = busy_seconds

    def get_retry_decision(self, *, exception: BaseException, job: Any) -> RetryDecision | None:
        if isinstance(exception, JobReleased):
            return RetryDecision(retry_in={"seconds": 0})
        if isinstance(exception, JobBusy):
            return RetryDecision(retry_in={"seconds": int(self.busy_seconds) + 1})
        return None  # anything else was recorded on the job row already


def make_app(url: str, concurrency: int = 1) -> procrastinate.App:
    """A procrastinate app on the database ``url`` (its schema, if the URL names one), its
    connection pool sized for a worker running ``concurrency`` tasks: its LISTEN, fetch and
    heartbeat, and one finish per task (psycopg_pool's default keeps 4 open per process)."""
    conninfo, schema = pg_conninfo(url)
    # procrastinate's own writes (fetch, heartbeat, finish) need no WAL flush wait: the job row is
    # the truth, and a fetch or finish lost in a database crash is redone (stalled-job retry, row checks)
    options = "-c synchronous_commit=off" + (f" -c search_path={schema}" if schema else "")
    kwargs: dict[str, Any] = {"options": options}
    return procrastinate.App(connector=procrastinate.PsycopgConnector(
        conninfo=conninfo, kwargs=kwargs, min_size=1, max_size=concurrency + 3))


class QueueWorker:
    """One worker process: ``concurrency`` tasks at a time (threads)."""

    def __init__(self, options: WorkerOptions, concurrency: int = 1) -> None:
        self.options, self.concurrency = options, concurrency
        self.url = database_url(options.data_dir)
        self.id = f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"
        reserve_pool_size(3 * concurrency + 2)  # per job: the task, its lease keeper, its watchdog
        conn = connect(self.url)
        try:
            check_schema(conn)  # a worker never migrates: an older schema is an error at start
        finally:
            conn.close()
        from store.blobs import BlobStore

        self.blobs = BlobStore(blob_dir(options.data_dir))
        self.app = make_app(self.url, concurrency)
        # procrastinate calls a job stalled when its worker missed heartbeats this long: longer than
        # the lease, so a process starved of CPU for a moment is not mistaken for a dead one
        self.stalled_seconds = max(2.0 * options.lease_seconds, STALLED_MIN_S)
        self.stopping = threading.Event()
        self._lock = threading.Lock()
        self._running: dict[str, Claim] = {}  # job id -> claim, of the tasks running now
        self._released: set[str] = set()
        self._pworker: Any = None
        self.exit_code = 0
        self._register_tasks()

    def _register_tasks(self) -> None:
        retry = _Retry(self.options.lease_seconds)
        for name in TASKS.values():
            self.app.task(name=name, queue=QUEUE, retry=retry)(self._task)

    # ---- one task ---------------------------------------------------------

    def _task(self, job_id: str) -> str:
        """Run job ``job_id`` (a thread of this process). Returns the outcome."""
        if self.stopping.is_set():
            raise JobReleased(job_id)
        try:
            return self._run_task(job_id)
        except OperationalError as e:
            # the database went away mid-task: the row is left running with a lease that expires;
            # retried a lease later, the task claims it again (or finds it done)
            log.warning("worker %s: job %s: database error (%s); retrying in %.0f s", self.id, job_id,
                        str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__,
                        self.options.lease_seconds + 1)
            raise JobBusy(job_id) from e

    def _run_task(self, job_id: str) -> str:
        conn = connect(self.url)
        try:
            claim = claim_job_by_id(conn, job_id, self.id, self.options.lease_seconds)
            if claim == "busy":
                raise JobBusy(job_id)
            if not isinstance(claim, Claim):
                log.info("worker %s: job %s not run (%s)", self.id, job_id, claim)
                return claim
            with self._lock:
                self._running[job_id] = claim
            try:
                log.info("worker %s: job %s attempt %d", self.id, job_id, claim.attempt)
                watchdog = Watchdog(self.url, claim, job_max_run_seconds(claim, self.options.max_run_seconds),
                                    self.options.stop_grace_seconds, job_thread=True,
                                    stop_pool=self._stop_pool, on_stuck=lambda: self._on_stuck(job_id))
                stopped = False
                try:
                    with LeaseKeeper(self.url, self.id, claim, self.options.lease_seconds), watchdog:
                        outcome = run_claimed_job(conn, self.blobs, claim, self.options.progress_min_interval,
                                                  self.options.detect_threads)
                except JobStopped:
                    watchdog.finish()  # an interruption that landed inside __exit__ skipped it
                    outcome, stopped = watchdog.reason or "stopped", True
                    log.warning("worker %s: job %s stopped (%s)", self.id, job_id, outcome)
                    if outcome == "timeout":  # a fresh process for the next job
                        self.exit_code = EXIT_STUCK
                        threading.Thread(target=self.request_stop, daemon=True).start()
                        return outcome
            finally:
                with self._lock:
                    self._running.pop(job_id, None)
                    released = job_id in self._released
                    self._released.discard(job_id)
            log.info("worker %s: job %s %s", self.id, job_id, outcome)
            # given back (shutdown, or a claim lost in a crash): run it again. The watchdog
            # stops a job whose claim is gone as "cancelled": the row says which it was.
            if outcome in ("lost", "cancelled", "stopped") and (released or self._row_status(
                    conn, job_id, fresh=stopped) == "queued"):
                raise JobReleased(job_id)
            return outcome
        finally:
            conn.close()

    def _row_status(self, conn: Any, job_id: str, *, fresh: bool) -> str | None:
        """The job row's status; on a new connection when ``fresh`` (a job
        thread interrupted mid-query leaves its own connection unusable)."""
        if not fresh:
            return job_status(conn, job_id)
        other = connect(self.url)
        try:
            return job_status(other, job_id)
        finally:
            other.close()

    def _stop_pool(self) -> None:
        """Kill the subset search's pool for a stopped job, unless another
        job of this process is running (it may be using the pool)."""
        from calib.subset.parallel import kill_pool

        with self._lock:
            alone = len(self._running) <= 1
        if alone:
            kill_pool()

    def _on_stuck(self, job_id: str) -> None:
        """Job ``job_id`` did not leave within the grace period: give the
        other jobs back, record the stop, and leave (the watchdog exits)."""
        self.stopping.set()
        with self._lock:
            others = [c for j, c in self._running.items() if j != job_id]
        try:
            conn = connect(self.url)
            try:
                for claim in others:
                    release_job(conn, claim)
                worker_stopped(conn, self.id)
            finally:
                conn.close()
        except Exception:  # leaving anyway: their leases expire
            log.exception("worker %s: could not give jobs back before exiting", self.id)
        self._leave(EXIT_STUCK)

    def _leave(self, code: int) -> None:
        """End the process with ``code``. After a timeout a ``calsvc worker``
        with no supervisor re-executes itself (a fresh process, same command)."""
        if code == EXIT_STUCK and self.options.parent_pid is None:
            log.warning("worker %s: re-executing (a fresh process after a timed-out job)", self.id)
        logging.shutdown()
        if code == EXIT_STUCK and self.options.parent_pid is None:
            os.execv(sys.executable, [sys.executable, *sys.orig_argv[1:]])
        os._exit(code)

    # ---- the process ------------------------------------------------------

    def run(self) -> int:
        """Run until SIGTERM / SIGINT (or the parent process is gone), then
        end the process: a job thread still inside a pipeline step was given
        back already and can write nothing (its claim is gone), so it is not
        waited for."""
        loop = asyncio.new_event_loop()
        try:
            loop.run_until_complete(self._main())
        finally:
            with self._lock:
                busy = bool(self._running)
            if not busy:
                loop.run_until_complete(loop.shutdown_default_executor())
                loop.close()
        if busy:
            log.info("worker %s: exiting with given-back job threads still unwinding", self.id)
            self._leave(self.exit_code)
        if self.exit_code == EXIT_STUCK and self.options.parent_pid is None:
            self._leave(self.exit_code)
        return self.exit_code

    def request_stop(self) -> None:
        """Stop fetching and give back the jobs in progress."""
        if self.stopping.is_set():
            return
        log.info("worker %s: stopping", self.id)
        self.stopping.set()
        with self._lock:
            running = list(self._running.values())
            self._released.update(c.job_id for c in running)
        conn = connect(self.url)
        try:
            for claim in running:
                log.info("worker %s: job %s given back=%s", self.id, claim.job_id, release_job(conn, claim))
        except Exception:
            log.exception("worker %s: could not give jobs back", self.id)
        finally:
            conn.close()
        if self._pworker is not None:
            self._pworker.stop()

    async def _main(self) -> None:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(sig, lambda: threading.Thread(target=self.request_stop, daemon=True).start())
        await asyncio.to_thread(self._register)
        backoff = 0.5
        side: asyncio.Task[None] | None = None
        try:
            while not self.stopping.is_set():
                try:
                    async with self.app.open_async():
                        self._pworker = procrastinate.worker.Worker(
                            self.app, queues=[QUEUE], name=self.id, concurrency=self.concurrency,
                            install_signal_handlers=False, fetch_job_polling_interval=self.options.poll_seconds,
                            update_heartbeat_interval=self.stalled_seconds / 5,
                            stalled_worker_timeout=self.stalled_seconds,
                            shutdown_graceful_timeout=max(1.0, self.options.lease_seconds),
                            delete_jobs="successful")
                        side = asyncio.create_task(self._maintenance())
                        if self.stopping.is_set():
                            break
                        await self._pworker.run()
                        backoff = 0.5
                except (OperationalError + (procrastinate.exceptions.ConnectorException,)) as e:
                    log.warning("worker %s: database unreachable (%s); reconnecting in %.1f s", self.id,
                                str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__, backoff)
                finally:
                    if side is not None:
                        side.cancel()
                        side = None
                    self._pworker = None
                if not self.stopping.is_set():
                    await asyncio.sleep(backoff)
                    backoff = min(BACKOFF_MAX_S, backoff * 2)
        finally:
            await asyncio.to_thread(self._unregister)

    async def _maintenance(self) -> None:
        """Beside the procrastinate worker: our worker row's heartbeat (what
        /healthz counts), stalled-job recovery, and the parent-gone check."""
        every = max(0.5, min(self.options.lease_seconds / 3, 5.0))
        while True:
            try:
                if self.options.parent_pid is not None and os.getppid() != self.options.parent_pid:
                    log.warning("worker %s: parent process gone, exiting", self.id)
                    threading.Thread(target=self.request_stop, daemon=True).start()
                    return
                await asyncio.to_thread(self._beat)
                for job in await self.app.job_manager.get_stalled_jobs(
                        queue=QUEUE, seconds_since_heartbeat=self.stalled_seconds):
                    try:
                        await self.app.job_manager.retry_job(job)
                        log.warning("worker %s: stalled queue job %s (%s) retried", self.id, job.id,
                                    job.task_kwargs.get("job_id"))
                    except Exception:  # noqa: BLE001 -- another worker retried it first
                        log.info("worker %s: stalled job %s already retried", self.id, job.id)
            except asyncio.CancelledError:
                raise
            except Exception as e:  # noqa: BLE001 -- a database hiccup must not end maintenance
                log.warning("worker %s: maintenance failed: %s", self.id, e)
            await asyncio.sleep(every)

    def _register(self) -> None:
        conn = connect(self.url)
        try:
            register_worker(conn, self.id, os.getpid())
        finally:
            conn.close()

    def _beat(self) -> None:
        with self._lock:
            current = next(iter(self._running), None)
        conn = connect(self.url)
        try:
            worker_beat(conn, self.id, current)
        finally:
            conn.close()

    def _unregister(self) -> None:
        try:
            conn = connect(self.url)
            try:
                worker_stopped(conn, self.id)
            finally:
                conn.close()
        except Exception:
            log.exception("worker %s: could not record the stop", self.id)
