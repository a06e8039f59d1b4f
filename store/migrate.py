"""Apply ``migrations/NNNN_name.sql`` in order, one transaction each, and
record each applied version in ``schema_migrations``."""
from __future__ import annotations

import re
import sqlite3
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

# package data (store/migrations links to the checkout's migrations/; a wheel holds the files)
MIGRATIONS_DIR = Path(__file__).resolve().parent / "migrations"


# Python steps run right after a migration's SQL, in its transaction, keyed
# by the migration's name (not its number, which may change at merge)
def _backfill_fleet(conn: sqlite3.Connection) -> None:
    from store.figures import backfill_figures

    backfill_figures(conn)


AFTER_SQL: dict[str, Callable[[sqlite3.Connection], None]] = {"fleet": _backfill_fleet}
_NAME = re.compile(r"^(\d{4})_([a-z0-9_]+)\.sql$")


@dataclass(frozen=True)
class Migration:
    version: int
    name: str
    path: Path


def list_migrations(directory: Path = MIGRATIONS_DIR) -> list[Migration]:
    """The migration files of ``directory``, by version. Raises ValueError on
    a duplicate version or a gap (0001, 0002, ... must be contiguous)."""
    if not directory.is_dir():  # an install without its package data must not look like "nothing to do"
        raise FileNotFoundError(f"migrations directory {directory} not found")
    found: list[Migration] = []
    for p in sorted(directory.glob("*.sql")):
        m = _NAME.match(p.name)
        if not m:
            raise ValueError(f"migration file name {p.name!r} is not NNNN_name.sql")
        found.append(Migration(int(m.group(1)), m.group(2), p))
    versions = [m.version for m in found]
    if versions != list(range(1, len(found) + 1)):
        raise ValueError(f"migration versions must be 1..N without gaps, got {versions}")
    return found


def applied_versions(conn: sqlite3.Connection) -> set[int]:
    _ensure_table(conn)
    return {r[0] for r in conn.execute("SELECT version FROM schema_migrations")}


def migrate(conn: sqlite3.Connection, directory: Path = MIGRATIONS_DIR) -> list[int]:
    """Apply the pending migrations; return the versions applied now.

    Each file runs inside its own ``BEGIN IMMEDIATE`` transaction together
    with its ``schema_migrations`` row, so a failing file leaves no trace and
    concurrent migrators (server and workers starting together) apply each
    version exactly once.
    """
    _ensure_table(conn)
    done_now: list[int] = []
    for mig in list_migrations(directory):
        sql = mig.path.read_text()
        conn.execute("BEGIN IMMEDIATE")
        try:
            if conn.execute("SELECT 1 FROM schema_migrations WHERE version = ?",
                            (mig.version,)).fetchone():
                conn.execute("ROLLBACK")
                continue
            for stmt in _statements(sql):
                conn.execute(stmt)
            if mig.name in AFTER_SQL:
                AFTER_SQL[mig.name](conn)
            conn.execute("INSERT INTO schema_migrations (version, name, applied_at) VALUES (?, ?, ?)",
                         (mig.version, mig.name, time.time()))
            conn.execute("COMMIT")
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        done_now.append(mig.version)
    return done_now


def _ensure_table(conn: sqlite3.Connection) -> None:
    conn.execute(
        "CREATE TABLE IF NOT EXISTS schema_migrations ("
        " version INTEGER PRIMARY KEY, name TEXT NOT NULL, applied_at REAL NOT NULL)"
    )


def _statements(sql: str) -> list[str]:
    """Split a migration into statements (executescript would COMMIT on its
    own and break the one-transaction-per-file rule)."""
    out: list[str] = []
    buf = ""
    for line in sql.splitlines(keepends=True):
        buf += line
        if sqlite3.complete_statement(buf):
            stmt = buf.strip()
            if _strip_comments(stmt):
                out.append(stmt)
            buf = ""
    if _strip_comments(buf.strip()):
        raise ValueError(f"incomplete SQL statement at end of migration: {buf[:80]!r}")
    return out


def _strip_comments(stmt: str) -> str:
    return "\n".join(l for l in stmt.splitlines() if not l.strip().startswith("--")).strip()
