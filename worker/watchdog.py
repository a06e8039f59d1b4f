"""Stopping a running job from outside its computation (docs/hardening.md):
a thread that checks, several times a second, whether the job is still
ours (a cancel or a lost lease ends it) and whether it has run past its
``max_run_seconds`` (then it fails with ``timeout``). To stop the job it

1. interrupts the main thread (a signal whose handler raises
   :class:`JobStopped` at the next Python bytecode: between two solves of a
   subset search, between two images of the detection...),
2. kills the subset search's process pool (its children stop at once),
3. and, if the main thread is still in the job after ``grace_seconds``
   (stuck in one long native call), ends the worker process: the
   supervisor starts a new one.
"""
from __future__ import annotations

import logging
import os
import signal
import threading
import time

from store import connect
from store.jobs import Claim, fail_job, still_owned

log = logging.getLogger(__name__)

STOP_SIGNAL = signal.SIGUSR1
CHECK_SECONDS = 0.25
EXIT_STUCK = 75  # the worker's exit status when it had to leave a stuck job


class JobStopped(BaseException):
    """Raised in the main thread when the running job was cancelled, lost,
    or timed out (``reason``: "cancelled" | "timeout")."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class Watchdog:
    """Context manager around one job run in the main thread."""

    def __init__(self, db_url: str, claim: Claim, max_run_seconds: float, grace_seconds: float,
                 check_seconds: float = CHECK_SECONDS) -> None:
        self.db_url, self.claim = db_url, claim
        self.max_run_seconds, self.grace_seconds, self.check_seconds = max_run_seconds, grace_seconds, check_seconds
        self.reason: str | None = None
        self._done = threading.Event()
        # signals and the process exit only when the job runs in the main
        # thread of a worker process (not when a test runs a worker in a thread)
        self._main = threading.main_thread().ident if threading.current_thread() is threading.main_thread() else None
        self._thread = threading.Thread(target=self._run, name=f"watchdog-{claim.job_id[:8]}", daemon=True)

    def __enter__(self) -> Watchdog:
        if self._main is not None:
            signal.signal(STOP_SIGNAL, self._on_signal)
        self._t0 = time.monotonic()
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._done.set()
        self._thread.join(timeout=5)
        if self._main is not None:  # ignored from now on: a late stop signal must not end the process
            signal.signal(STOP_SIGNAL, signal.SIG_IGN)

    def _on_signal(self, signum: int, frame: object) -> None:
        if not self._done.is_set() and self.reason is not None:
            raise JobStopped(self.reason)

    def _run(self) -> None:
        conn = connect(self.db_url)
        try:
            while not self._done.wait(self.check_seconds):
                try:
                    if time.monotonic() - self._t0 > self.max_run_seconds:
                        fail_job(conn, self.claim, "timeout", f"the job ran longer than its limit of "
                                 f"{self.max_run_seconds:g} s and was stopped",
                                 {"max_run_seconds": self.max_run_seconds})
                        self._stop("timeout")
                        return
                    if not still_owned(conn, self.claim):
                        self._stop("cancelled")
                        return
                except Exception:  # a busy database must not end the watchdog
                    log.exception("watchdog check failed")
        finally:
            conn.close()

    def _stop(self, reason: str) -> None:
        from calib.subset.parallel import kill_pool

        self.reason = reason
        log.warning("job %s %s: stopping it", self.claim.job_id, reason)
        deadline = time.monotonic() + self.grace_seconds
        while not self._done.is_set():
            if self._main is not None:
                signal.pthread_kill(self._main, STOP_SIGNAL)
            kill_pool()
            if self._done.wait(0.1):
                return
            if time.monotonic() > deadline and self._main is not None:
                log.error("job %s did not stop within %.1f s; ending worker process %d",
                          self.claim.job_id, self.grace_seconds, os.getpid())
                os._exit(EXIT_STUCK)
