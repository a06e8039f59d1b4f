"""Worker process registry: one row per worker process with a heartbeat
(what /healthz counts and what tests use to find a worker's pid)."""
from __future__ import annotations

import socket
import time
from dataclasses import dataclass

from store.db import Conn, write_tx


@dataclass(frozen=True)
class WorkerRow:
    id: str
    pid: int
    host: str
    started_at: float
    heartbeat_at: float
    current_job: str | None
    stopped_at: float | None


def register_worker(conn: Conn, worker_id: str, pid: int, now: float | None = None) -> None:
    now = time.time() if now is None else now
    with write_tx(conn):
        conn.execute("INSERT INTO workers (id, pid, host, started_at, heartbeat_at) VALUES (?, ?, ?, ?, ?)",
                     (worker_id, pid, socket.gethostname(), now, now))


def worker_beat(conn: Conn, worker_id: str, current_job: str | None,
                now: float | None = None) -> None:
    now = time.time() if now is None else now
    with write_tx(conn, durable=False):
        conn.execute("UPDATE workers SET heartbeat_at = ?, current_job = ? WHERE id = ?",
                     (now, current_job, worker_id))


def worker_stopped(conn: Conn, worker_id: str, now: float | None = None) -> None:
    now = time.time() if now is None else now
    with write_tx(conn):
        conn.execute("UPDATE workers SET stopped_at = ?, current_job = NULL WHERE id = ?", (now, worker_id))


def live_workers(conn: Conn, within_seconds: float, now: float | None = None) -> list[WorkerRow]:
    """Workers not stopped whose last heartbeat is at most ``within_seconds`` old."""
    now = time.time() if now is None else now
    rows = conn.execute("SELECT * FROM workers WHERE stopped_at IS NULL AND heartbeat_at >= ? ORDER BY started_at",
                        (now - within_seconds,)).fetchall()
    return [WorkerRow(**dict(r)) for r in rows]


def prune_workers(conn: Conn, older_than_seconds: float, now: float | None = None) -> int:
    """Delete rows of workers gone for longer than ``older_than_seconds``."""
    now = time.time() if now is None else now
    with write_tx(conn):
        return conn.execute("DELETE FROM workers WHERE heartbeat_at < ?", (now - older_than_seconds,)).rowcount
