"""Background heartbeat: renews the job lease (and the worker row) every
lease/3 seconds while the pipeline runs in the main thread."""
from __future__ import annotations

import logging
import threading

from store import connect
from store.db import Conn, OperationalError
from store.jobs import Claim, heartbeat
from store.workers import worker_beat

log = logging.getLogger(__name__)


class LeaseKeeper:
    """Context manager; ``lost`` is set when the job stopped being ours."""

    def __init__(self, db_url: str, worker_id: str, claim: Claim, lease_seconds: float) -> None:
        self.db_url, self.worker_id, self.claim, self.lease_seconds = db_url, worker_id, claim, lease_seconds
        self.lost = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"lease-{claim.job_id[:8]}", daemon=True)

    def __enter__(self) -> LeaseKeeper:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=self.lease_seconds)

    def _run(self) -> None:
        conn: Conn | None = None  # own connection: connections are not for sharing across threads
        try:
            while not self._stop.wait(self.lease_seconds / 3):
                try:
                    conn = conn or connect(self.db_url)
                    if not heartbeat(conn, self.claim, self.lease_seconds):
                        self.lost.set()
                        return
                    worker_beat(conn, self.worker_id, self.claim.job_id)
                except Exception as e:  # noqa: BLE001 -- a busy or lost database must not kill the heartbeat
                    log.warning("heartbeat failed: %s", str(e).strip().splitlines()[0] if str(e).strip() else e)
                    conn = drop_if_broken(conn, e)
        finally:
            if conn is not None:
                conn.close()


def drop_if_broken(conn: Conn | None, error: Exception) -> Conn | None:
    """After ``error``: None (closed; the next use connects again) if it was
    the connection's (the database went away), else ``conn``."""
    if conn is not None and isinstance(error, OperationalError):
        try:
            conn.close()
        except Exception:  # noqa: BLE001 -- already unusable
            pass
        return None
    return conn
