"""Stopping a running job from outside its computation (docs/hardening.md):
a thread that checks, several times a second, whether the job is still
ours (a cancel or a lost lease ends it) and whether it has run past its
``max_run_seconds`` (then it fails with ``timeout``). To stop the job it

1. interrupts the job's thread at its next Python bytecode (between two
   solves of a subset search, between two images of the detection...): in
   the main thread of a local worker with a signal whose handler raises
   :class:`JobStopped`; in a job thread of the procrastinate worker, which
   signals cannot address, with an asynchronous exception raised in that
   thread only (``PyThreadState_SetAsyncExc``),
2. kills the subset search's process pool (its children stop at once),
3. and, if the job's thread is still in the job after ``grace_seconds``
   (stuck in one long native call), ends the worker process: the
   supervisor starts a new one (docs/postgresql.md for the procrastinate
   worker).
"""
from __future__ import annotations

import ctypes
import logging
import os
import signal
import threading
import time
from collections.abc import Callable

from store import connect
from store.db import Conn
from store.jobs import Claim, fail_job, still_owned

log = logging.getLogger(__name__)

STOP_SIGNAL = signal.SIGUSR1
CHECK_SECONDS = 0.25
ASYNC_RETRY_SECONDS = 0.5  # a thread interrupted inside a finally block may swallow one; raise again
EXIT_STUCK = 75  # the worker's exit status when it had to leave a stuck job


class JobStopped(BaseException):
    """Raised in the job's thread when the running job was cancelled, lost,
    or timed out (``reason``: "cancelled" | "timeout"; an asynchronous
    exception is raised without arguments: read the watchdog's ``reason``)."""

    def __init__(self, reason: str = "stopped") -> None:
        super().__init__(reason)
        self.reason = reason


def _set_async_exc(thread_id: int, exc: type[BaseException] | None) -> None:
    """Raise ``exc`` in thread ``thread_id`` at its next bytecode (None: withdraw a pending one)."""
    ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(thread_id),
                                               ctypes.py_object(exc) if exc is not None else None)


class Watchdog:
    """Context manager around one job run.

    In the main thread of a worker process (local workers): signals and
    the process exit. ``job_thread=True`` (the procrastinate worker's job
    threads): asynchronous exceptions in the calling thread, ``stop_pool``
    instead of killing the shared pool unconditionally (other threads'
    jobs may use it), and ``on_stuck`` to end the process past the grace.
    Otherwise (a test running a worker in a thread) only the checks."""

    def __init__(self, db_url: str, claim: Claim, max_run_seconds: float, grace_seconds: float,
                 check_seconds: float = CHECK_SECONDS, *, job_thread: bool = False,
                 stop_pool: Callable[[], None] | None = None,
                 on_stuck: Callable[[], None] | None = None) -> None:
        self.db_url, self.claim = db_url, claim
        self.max_run_seconds, self.grace_seconds, self.check_seconds = max_run_seconds, grace_seconds, check_seconds
        self.reason: str | None = None
        self._done = threading.Event()
        self._lock = threading.Lock()  # a pending asynchronous exception is withdrawn atomically with _done
        in_main = threading.current_thread() is threading.main_thread()
        # signals and the process exit only when the job runs in the main
        # thread of a worker process (not when a test runs a worker in a thread)
        self._main = threading.main_thread().ident if in_main and not job_thread else None
        self._job_thread = threading.get_ident() if job_thread else None
        self._stop_pool = stop_pool
        self._on_stuck = on_stuck
        self._thread = threading.Thread(target=self._run, name=f"watchdog-{claim.job_id[:8]}", daemon=True)

    def __enter__(self) -> Watchdog:
        if self._main is not None:
            signal.signal(STOP_SIGNAL, self._on_signal)
        self._t0 = time.monotonic()
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.finish()

    def finish(self) -> None:
        """The job left: stop checking and interrupting (idempotent)."""
        with self._lock:
            self._done.set()
            if self._job_thread is not None:  # none may land after the job left
                _set_async_exc(self._job_thread, None)
        self._thread.join(timeout=5)
        if self._main is not None:  # ignored from now on: a late stop signal must not end the process
            signal.signal(STOP_SIGNAL, signal.SIG_IGN)

    def _on_signal(self, signum: int, frame: object) -> None:
        if not self._done.is_set() and self.reason is not None:
            raise JobStopped(self.reason)

    def _run(self) -> None:
        from worker.lease import drop_if_broken

        conn: Conn | None = None
        try:
            while not self._done.wait(self.check_seconds):
                try:
                    conn = conn or connect(self.db_url)
                    if time.monotonic() - self._t0 > self.max_run_seconds:
                        fail_job(conn, self.claim, "timeout", f"the job ran longer than its limit of "
                                 f"{self.max_run_seconds:g} s and was stopped",
                                 {"max_run_seconds": self.max_run_seconds})
                        self._stop("timeout")
                        return
                    if not still_owned(conn, self.claim):
                        self._stop("cancelled")
                        return
                except Exception as e:  # noqa: BLE001 -- a busy or lost database must not end the watchdog
                    log.warning("watchdog check failed: %s", str(e).strip().splitlines()[0] if str(e).strip() else e)
                    conn = drop_if_broken(conn, e)
        finally:
            if conn is not None:
                conn.close()

    def _interrupt(self) -> None:
        if self._main is not None:
            signal.pthread_kill(self._main, STOP_SIGNAL)
        elif self._job_thread is not None:
            with self._lock:
                if not self._done.is_set():
                    _set_async_exc(self._job_thread, JobStopped)

    def _stop(self, reason: str) -> None:
        from calib.subset.parallel import kill_pool

        self.reason = reason
        log.warning("job %s %s: stopping it", self.claim.job_id, reason)
        t0 = time.monotonic()
        deadline = t0 + self.grace_seconds
        last_async = -ASYNC_RETRY_SECONDS
        while not self._done.is_set():
            now = time.monotonic()
            if self._job_thread is None or now - last_async >= ASYNC_RETRY_SECONDS:
                self._interrupt()
                last_async = now
            (self._stop_pool or kill_pool)()
            if self._done.wait(0.1):
                return
            if time.monotonic() > deadline and (self._main is not None or self._on_stuck is not None):
                log.error("job %s did not stop within %.1f s; ending worker process %d",
                          self.claim.job_id, self.grace_seconds, os.getpid())
                if self._on_stuck is not None:
                    self._on_stuck()
                os._exit(EXIT_STUCK)


def job_max_run_seconds(claim: Claim, cap: float) -> float:
    """The job's ``config.max_run_seconds``, capped by the worker's limit ``cap`` (s)."""
    asked = claim.config.get("max_run_seconds") if isinstance(claim.config, dict) else None
    return min(float(asked), cap) if isinstance(asked, int | float) and asked > 0 else cap
