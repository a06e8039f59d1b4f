"""Database connections on SQLite (the embedded default) or PostgreSQL,
behind one small API: ``conn.execute(sql, params)`` with ``?`` placeholders,
rows addressable by index and by column name, autocommit reads, and short
write transactions through :func:`write_tx`.

Where the database is: ``CALSVC_DATABASE_URL`` (``sqlite:///PATH`` or
``postgresql://USER@HOST:PORT/DB``), default the SQLite file inside the data
dir. See docs/postgresql.md for how queries stay portable.

SQLite: WAL, busy_timeout, foreign keys; ``BEGIN IMMEDIATE`` takes the write
lock up front, so two writers never deadlock upgrading a read lock.
PostgreSQL: psycopg 3 with a connection pool per process; a write
transaction takes one transaction-scoped advisory lock first, so writers are
serialised exactly as SQLite serialises them and every read-then-write in a
``write_tx`` body stays correct on both backends without per-query care.
"""
from __future__ import annotations

import hashlib
import os
import re
import sqlite3
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path
from typing import Any, Protocol
from urllib.parse import parse_qsl, urlencode, urlsplit, urlunsplit

DB_FILENAME = "calsvc.sqlite3"
BUSY_TIMEOUT_MS = 10_000
DATABASE_URL_ENV = "CALSVC_DATABASE_URL"
# the one advisory lock key every PostgreSQL write transaction takes (serialised writers, as on SQLite)
WRITE_LOCK_KEY = 0x63616C737663  # "calsvc"
PG_CONNECT_TIMEOUT_S = 10.0
PG_POOL_MAX = int(os.environ.get("CALSVC_DATABASE_POOL_SIZE", "8"))


class DatabaseConfigError(Exception):
    """``CALSVC_DATABASE_URL`` is malformed or names a database that cannot be reached."""


try:  # psycopg is a dependency, but SQLite-only code paths must not need it importable
    import psycopg
    import psycopg.errors
    from psycopg_pool import ConnectionPool

    IntegrityError: tuple[type[Exception], ...] = (sqlite3.IntegrityError, psycopg.IntegrityError)
    OperationalError: tuple[type[Exception], ...] = (sqlite3.OperationalError, psycopg.OperationalError)
    DbError: tuple[type[Exception], ...] = (sqlite3.Error, psycopg.Error)
except ImportError:  # pragma: no cover
    psycopg = None  # type: ignore[assignment]
    IntegrityError = (sqlite3.IntegrityError,)
    OperationalError = (sqlite3.OperationalError,)
    DbError = (sqlite3.Error,)


class Cursor(Protocol):
    rowcount: int

    def fetchone(self) -> Any: ...
    def fetchall(self) -> list[Any]: ...
    def __iter__(self) -> Iterator[Any]: ...


class Conn(Protocol):
    """What the store's functions need of a connection (sqlite3.Connection
    has it; :class:`PgConnection` provides it on PostgreSQL)."""

    @property
    def in_transaction(self) -> bool: ...
    def execute(self, sql: str, parameters: Sequence[Any] = ..., /) -> Any: ...
    def close(self) -> None: ...


def db_path(data_dir: Path | str) -> Path:
    """The SQLite database file inside a data dir (the default database)."""
    return Path(data_dir) / DB_FILENAME


def database_url(data_dir: Path | str) -> str:
    """The database of ``data_dir``: ``CALSVC_DATABASE_URL`` if set, else
    ``sqlite:///<data_dir>/calsvc.sqlite3``. ``{data_dir}`` in the URL is
    replaced by a short tag of the data dir's absolute path (one PostgreSQL
    database holding several instances, each in its own ``?schema=``)."""
    url = os.environ.get(DATABASE_URL_ENV, "").strip()
    if not url:
        return "sqlite:///" + str(db_path(data_dir))
    if "{data_dir}" in url:
        tag = hashlib.sha256(str(Path(data_dir).resolve()).encode()).hexdigest()[:12]
        url = url.replace("{data_dir}", f"d{tag}")
    return url


def dialect_of(url: str) -> str:
    """'sqlite' or 'postgresql' (DatabaseConfigError for anything else)."""
    scheme = url.split(":", 1)[0].lower()
    if scheme == "sqlite":
        return "sqlite"
    if scheme in ("postgresql", "postgres"):
        return "postgresql"
    raise DatabaseConfigError(f"{DATABASE_URL_ENV}={redact(url)!r}: the scheme must be sqlite:// or postgresql://")


def dialect(conn: Conn) -> str:
    return "postgresql" if isinstance(conn, PgConnection) else "sqlite"


def connect(target: Path | str) -> Conn:
    """Open a connection to ``target``: a database URL (see
    :func:`database_url`) or the path of an SQLite file (created if missing).

    SQLite: autocommit mode (``isolation_level=None``), rows are ``sqlite3.Row``.
    PostgreSQL: a connection from this process's pool for that URL, in
    autocommit mode; ``close()`` gives it back.
    """
    if isinstance(target, Path) or not re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*://", str(target)):
        return _connect_sqlite(Path(target))
    url = str(target)
    if dialect_of(url) == "sqlite":
        if not url.startswith("sqlite:///"):
            raise DatabaseConfigError(f"{DATABASE_URL_ENV}={url!r}: write sqlite:///relative/path or sqlite:////abs/path")
        return _connect_sqlite(Path(url[len("sqlite:///"):]))
    return PgConnection(_pool(url))


def connect_data_dir(data_dir: Path | str) -> Conn:
    """A connection to the database of ``data_dir`` (:func:`database_url`)."""
    return connect(database_url(data_dir))


def _connect_sqlite(path: Path) -> sqlite3.Connection:
    path.parent.mkdir(parents=True, exist_ok=True)
    conn = sqlite3.connect(str(path), timeout=BUSY_TIMEOUT_MS / 1000, isolation_level=None,
                           check_same_thread=False)
    conn.row_factory = sqlite3.Row
    conn.execute(f"PRAGMA busy_timeout = {BUSY_TIMEOUT_MS}")
    conn.execute("PRAGMA journal_mode = WAL")
    conn.execute("PRAGMA synchronous = NORMAL")
    conn.execute("PRAGMA foreign_keys = ON")
    return conn


@contextmanager
def write_tx(conn: Conn, *, durable: bool = True) -> Iterator[Conn]:
    """One short write transaction, rolled back on any exception. Keep the
    body free of slow work (no I/O besides SQL).

    durable=False (PostgreSQL: ``synchronous_commit = off`` for this
    transaction, no WAL flush wait) is for writes that are redone or
    re-derived if a database crash loses them: claims, progress, heartbeats.
    Creating a job and its terminal state are always durable."""
    begin(conn, durable=durable)
    try:
        yield conn
    except BaseException:
        conn.execute("ROLLBACK")
        raise
    else:
        conn.execute("COMMIT")


def begin(conn: Conn, *, durable: bool = True) -> None:
    """Start a write transaction holding the database's write lock."""
    if isinstance(conn, PgConnection):  # one round trip (simple query protocol: several statements)
        conn.execute("BEGIN; " + ("" if durable else "SET LOCAL synchronous_commit TO off; ")
                     + f"SELECT pg_advisory_xact_lock({WRITE_LOCK_KEY})")
        return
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


class BatchResult:
    """What one statement of :func:`write_batch` returned: ``rowcount`` and ``rows``."""

    def __init__(self, rowcount: int, rows: list[Any]) -> None:
        self.rowcount, self.rows = rowcount, rows

    def fetchone(self) -> Any:
        return self.rows[0] if self.rows else None


def write_batch(conn: Conn, statements: Sequence[tuple[str, Sequence[Any]]], *,
                durable: bool = True) -> list[BatchResult]:
    """``statements`` ((sql, parameters) pairs) as one write transaction, as
    :func:`write_tx` would run them (the write lock first, all or nothing),
    and what each returned. On PostgreSQL they are sent in one round trip
    (psycopg's pipeline mode) instead of one per statement: a statement
    cannot depend on a Python look at an earlier one's result, so say such
    conditions in SQL (``WHERE EXISTS``). The hot writes of a job (claim,
    progress, heartbeat, terminal status) use it (docs/postgresql.md)."""
    if not isinstance(conn, PgConnection) or not psycopg.Pipeline.is_supported():
        with write_tx(conn, durable=durable):
            out = []
            for sql, params in statements:
                cur = conn.execute(sql, params)
                out.append(BatchResult(cur.rowcount, cur.fetchall()))
            return out
    raw = conn.raw
    try:
        with raw.pipeline():
            raw.execute("BEGIN")
            if not durable:
                raw.execute("SET LOCAL synchronous_commit TO off")
            raw.execute(f"SELECT pg_advisory_xact_lock({WRITE_LOCK_KEY})")
            curs = [raw.execute(translate(sql), tuple(params)) if params else raw.execute(sql)
                    for sql, params in statements]
            raw.execute("COMMIT")
        return [BatchResult(c.rowcount, c.fetchall() if c.description else []) for c in curs]
    except BaseException:
        try:
            if raw.info.transaction_status in (psycopg.pq.TransactionStatus.INTRANS,
                                               psycopg.pq.TransactionStatus.INERROR):
                raw.rollback()
        except psycopg.Error:  # a broken connection: the pool discards it; the first error is the one to see
            pass
        raise


def rollback_if_open(conn: Conn) -> None:
    """Roll back a transaction left open by an interrupted write."""
    if conn.in_transaction:
        conn.execute("ROLLBACK")


def redact(url: str) -> str:
    """``url`` without its password (for messages and logs)."""
    return re.sub(r"(://[^:/@]+):[^@]*@", r"\1:***@", url)


# ---- PostgreSQL ---------------------------------------------------------

class Row(tuple):
    """A result row like ``sqlite3.Row``: ``row[0]``, ``row["name"]``,
    ``row.keys()`` and ``dict(row)``."""

    _index: dict[str, int]

    def __getitem__(self, key: Any) -> Any:
        if isinstance(key, str):
            return tuple.__getitem__(self, self._index[key])
        return tuple.__getitem__(self, key)

    def keys(self) -> list[str]:
        return list(self._index)


def _row_factory(cursor: Any) -> Any:
    desc = cursor.description
    index = {c.name: i for i, c in enumerate(desc)} if desc else {}

    def make(values: Sequence[Any]) -> Row:
        r = Row(values)
        r._index = index
        return r
    return make


@lru_cache(maxsize=1024)
def translate(sql: str) -> str:
    """SQLite-style SQL to psycopg's: ``?`` placeholders become ``%s`` and a
    literal ``%`` becomes ``%%`` (quoted strings and identifiers untouched
    for ``?``)."""
    out: list[str] = []
    quote: str | None = None
    for ch in sql:
        if quote:
            out.append("%%" if ch == "%" else ch)
            if ch == quote:
                quote = None
        elif ch in ("'", '"'):
            quote = ch
            out.append(ch)
        elif ch == "?":
            out.append("%s")
        elif ch == "%":
            out.append("%%")
        else:
            out.append(ch)
    return "".join(out)


class _PgCursor:
    def __init__(self, cur: Any) -> None:
        self._cur = cur
        self.rowcount: int = cur.rowcount

    def fetchone(self) -> Any:
        return self._cur.fetchone() if self._cur.description else None

    def fetchall(self) -> list[Any]:
        return self._cur.fetchall() if self._cur.description else []

    def __iter__(self) -> Iterator[Any]:
        return iter(self.fetchall())


class PgConnection:
    """A pooled psycopg connection with the sqlite3-like surface the store uses."""

    def __init__(self, pool: Any) -> None:
        self._pool = pool
        self._raw: Any = pool.getconn()

    @property
    def in_transaction(self) -> bool:
        return bool(self._raw.info.transaction_status != psycopg.pq.TransactionStatus.IDLE)

    @property
    def raw(self) -> Any:
        """The underlying psycopg connection (for tools needing more than execute)."""
        return self._raw

    def execute(self, sql: str, parameters: Sequence[Any] = (), /) -> _PgCursor:
        if self._raw is None:
            raise psycopg.InterfaceError("connection closed")
        if parameters:
            return _PgCursor(self._raw.execute(translate(sql), tuple(parameters)))
        return _PgCursor(self._raw.execute(sql))

    def close(self) -> None:
        raw, self._raw = self._raw, None
        if raw is None:
            return
        try:
            # not ACTIVE: a thread interrupted mid-query (worker.watchdog) leaves it so; the pool closes those
            if raw.info.transaction_status in (psycopg.pq.TransactionStatus.INTRANS,
                                               psycopg.pq.TransactionStatus.INERROR):
                raw.rollback()
        except psycopg.Error:
            pass
        self._pool.putconn(raw)


_pools: dict[str, Any] = {}
_pools_lock = threading.Lock()
_pools_pid = os.getpid()


def pg_conninfo(url: str) -> tuple[str, str | None]:
    """(libpq URL without our own ``schema`` parameter, that schema or None)."""
    parts = urlsplit(url)
    query = parse_qsl(parts.query, keep_blank_values=True)
    schema = next((v for k, v in query if k == "schema"), None)
    rest = [(k, v) for k, v in query if k != "schema"]
    if schema is not None and not re.fullmatch(r"[a-z_][a-z0-9_]{0,62}", schema):
        raise DatabaseConfigError(f"{DATABASE_URL_ENV}: schema {schema!r} must match [a-z_][a-z0-9_]*")
    scheme = "postgresql"
    return urlunsplit((scheme, parts.netloc, parts.path, urlencode(rest), "")), schema


def _pool(url: str) -> Any:
    global _pools_pid
    with _pools_lock:
        if os.getpid() != _pools_pid:  # a forked child must not share the parent's sockets
            _pools.clear()
            _pools_pid = os.getpid()
        pool = _pools.get(url)
        if pool is not None:
            return pool
        conninfo, schema = pg_conninfo(url)
        reason = _reason(conninfo)  # fails fast (refused, unknown database, bad role) before any pool exists
        if reason:
            raise DatabaseConfigError(f"cannot connect to {redact(url)}: {reason}")
        if schema is not None:
            _create_schema(conninfo, schema, url)

        def configure(c: Any) -> None:
            if schema is not None:
                c.execute(f"SET search_path TO {schema}")

        pool = ConnectionPool(conninfo, min_size=1, max_size=_pool_max, open=False, configure=configure,
                              kwargs={"autocommit": True, "row_factory": _row_factory,
                                      "connect_timeout": int(PG_CONNECT_TIMEOUT_S)},
                              timeout=60.0, name="calsvc")
        try:
            pool.open(wait=True, timeout=PG_CONNECT_TIMEOUT_S)
        except Exception as e:  # noqa: BLE001 -- PoolTimeout or a libpq error: say what we tried
            pool.close()
            raise DatabaseConfigError(f"cannot connect to {redact(url)}: {_reason(conninfo) or e}") from None
        _pools[url] = pool
        return pool


def _reason(conninfo: str) -> str:
    try:
        psycopg.connect(conninfo, connect_timeout=int(PG_CONNECT_TIMEOUT_S)).close()
    except psycopg.Error as e:
        return str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
    return ""


def _create_schema(conninfo: str, schema: str, url: str) -> None:
    try:
        with psycopg.connect(conninfo, autocommit=True, connect_timeout=int(PG_CONNECT_TIMEOUT_S)) as c:
            try:
                c.execute(f"CREATE SCHEMA IF NOT EXISTS {schema}")
            except psycopg.errors.UniqueViolation:  # created concurrently by another process
                pass
    except psycopg.OperationalError as e:
        raise DatabaseConfigError(f"cannot connect to {redact(url)}: {str(e).strip()}") from None


_pool_max = PG_POOL_MAX


def reserve_pool_size(n: int) -> None:
    """Let every PostgreSQL pool of this process hold at least ``n``
    connections (``CALSVC_DATABASE_POOL_SIZE`` is the default): a worker
    running N jobs at once holds three per job (the job, its lease keeper,
    its watchdog) plus its own."""
    global _pool_max
    with _pools_lock:
        _pool_max = max(_pool_max, n)
        for p in _pools.values():
            if p.max_size < _pool_max:
                p.resize(min_size=p.min_size, max_size=_pool_max)


def close_idle_pools() -> int:
    """Close this process's PostgreSQL pools that have no connection checked
    out (a test run makes one pool per data dir, each keeping a connection
    open: hundreds of them would exhaust the server's ``max_connections``).
    A later ``connect`` opens a new pool. Returns how many were closed."""
    closed = 0
    with _pools_lock:
        for url, p in list(_pools.items()):
            stats = p.get_stats()
            if stats.get("pool_size", 0) - stats.get("pool_available", 0) <= 0 and not stats.get("requests_waiting"):
                p.close()
                del _pools[url]
                closed += 1
    return closed


def close_pools() -> None:
    """Close this process's PostgreSQL pools (tests, clean shutdown)."""
    with _pools_lock:
        for p in _pools.values():
            p.close()
        _pools.clear()
