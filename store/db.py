"""SQLite connections: WAL, busy_timeout, foreign keys, and short write
transactions opened with ``BEGIN IMMEDIATE`` (the write lock is taken up
front, so two writers never deadlock upgrading a read lock)."""
from __future__ import annotations

import sqlite3
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

DB_FILENAME = "calsvc.sqlite3"
BUSY_TIMEOUT_MS = 10_000


def db_path(data_dir: Path | str) -> Path:
    """The database file inside a data dir."""
    return Path(data_dir) / DB_FILENAME


def connect(path: Path | str) -> sqlite3.Connection:
    """Open the database file ``path`` (created if missing).

    Autocommit mode (``isolation_level=None``): reads see the latest committed
    state; writes go through :func:`write_tx`. Rows are ``sqlite3.Row``.
    """
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    conn = sqlite3.connect(str(path), timeout=BUSY_TIMEOUT_MS / 1000, isolation_level=None,
                           check_same_thread=False)
    conn.row_factory = sqlite3.Row
    conn.execute(f"PRAGMA busy_timeout = {BUSY_TIMEOUT_MS}")
    conn.execute("PRAGMA journal_mode = WAL")
    conn.execute("PRAGMA synchronous = NORMAL")
    conn.execute("PRAGMA foreign_keys = ON")
    return conn


@contextmanager
def write_tx(conn: sqlite3.Connection) -> Iterator[sqlite3.Connection]:
    """One short write transaction: ``BEGIN IMMEDIATE`` ... ``COMMIT``, rolled
    back on any exception. Keep the body free of slow work (no I/O besides SQL)."""
    _begin_immediate(conn)
    try:
        yield conn
    except BaseException:
        conn.execute("ROLLBACK")
        raise
    else:
        conn.execute("COMMIT")


def _begin_immediate(conn: sqlite3.Connection) -> None:
    # busy_timeout covers most contention; retry a little on top for the rare
    # SQLITE_BUSY returned without waiting (e.g. WAL recovery by another process).
    deadline = time.monotonic() + BUSY_TIMEOUT_MS / 1000
    while True:
        try:
            conn.execute("BEGIN IMMEDIATE")
            return
        except sqlite3.OperationalError as e:
            if "locked" not in str(e) and "busy" not in str(e) or time.monotonic() > deadline:
                raise
            time.sleep(0.05)


def rollback_if_open(conn: sqlite3.Connection) -> None:
    """Roll back a transaction left open by an interrupted write."""
    if conn.in_transaction:
        conn.execute("ROLLBACK")
