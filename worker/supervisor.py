"""Keep N worker subprocesses alive (``python -m worker``); restart any that
die; on stop, SIGTERM them and SIGKILL what is left after a grace period."""
from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from worker.options import WAKE_SIGNAL, WorkerOptions

log = logging.getLogger(__name__)


class Supervisor:
    def __init__(self, n_workers: int, options: WorkerOptions, *, grace_seconds: float = 10.0,
                 check_seconds: float = 0.5, log_dir: Path | None = None) -> None:
        self.n_workers, self.options = n_workers, options
        self.grace_seconds, self.check_seconds = grace_seconds, check_seconds
        self.log_dir = log_dir
        self.procs: list[subprocess.Popen[bytes] | None] = [None] * n_workers
        self.restarts = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    def command(self) -> list[str]:
        o = self.options
        cmd = [sys.executable, "-m", "worker", "--data-dir", str(Path(o.data_dir).resolve()),
               "--lease-seconds", str(o.lease_seconds), "--poll-seconds", str(o.poll_seconds),
               "--parent-pid", str(os.getpid())]
        cmd += ["--max-decoded-pixels", str(o.max_decoded_pixels), "--max-run-seconds", str(o.max_run_seconds),
                "--stop-grace-seconds", str(o.stop_grace_seconds)]
        if o.detect_threads:
            cmd += ["--detect-threads", str(o.detect_threads)]
        return cmd

    def start(self) -> None:
        with self._lock:
            for i in range(self.n_workers):
                self.procs[i] = self._spawn(i)
        self._thread = threading.Thread(target=self._watch, name="supervisor", daemon=True)
        self._thread.start()

    def wake(self) -> None:
        """Tell every live worker a job is waiting (worker.loop.WAKE_SIGNAL:
        it claims now instead of after its idle wait)."""
        for pid in self.pids():
            try:
                os.kill(pid, WAKE_SIGNAL)
            except ProcessLookupError:  # exited since: the watcher restarts it
                pass

    def pids(self) -> list[int]:
        with self._lock:
            return [p.pid for p in self.procs if p is not None and p.poll() is None]

    def _spawn(self, i: int) -> subprocess.Popen[bytes]:
        out = None
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            out = open(self.log_dir / f"worker-{i}.log", "ab")
        p = subprocess.Popen(self.command(), stdout=out, stderr=subprocess.STDOUT if out else None)
        if out is not None:
            out.close()
        log.info("supervisor: started worker %d pid %d", i, p.pid)
        return p

    def _watch(self) -> None:
        while not self._stop.wait(self.check_seconds):
            with self._lock:
                for i, p in enumerate(self.procs):
                    if p is not None and p.poll() is not None and not self._stop.is_set():
                        log.warning("supervisor: worker %d (pid %d) exited with %s; restarting",
                                    i, p.pid, p.returncode)
                        self.restarts += 1
                        self.procs[i] = self._spawn(i)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        with self._lock:
            live = [p for p in self.procs if p is not None and p.poll() is None]
            for p in live:
                p.send_signal(signal.SIGTERM)
            deadline = time.monotonic() + self.grace_seconds
            for p in live:
                try:
                    p.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    log.warning("supervisor: worker pid %d ignored SIGTERM; killing", p.pid)
                    p.kill()
                    p.wait()
