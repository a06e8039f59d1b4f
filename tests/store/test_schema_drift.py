"""The two backends hold the same schema after `calsvc migrate` (tables,
columns, types, NOT NULL, defaults, keys, checks, indexes), and no query or
migration uses SQLite-only SQL. Runs on every --db: it needs both backends."""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from store.db import connect
from store.migrate import MIGRATIONS_DIR, migrate
from store.schema import describe

REPO = Path(__file__).resolve().parents[2]
CALSVC = Path(sys.executable).with_name("calsvc")


def _calsvc_migrate(data_dir: Path, url: str | None) -> str:
    env = {k: v for k, v in os.environ.items() if k != "CALSVC_DATABASE_URL"}
    if url:
        env["CALSVC_DATABASE_URL"] = url
    out = subprocess.run([str(CALSVC), "migrate", "--data-dir", str(data_dir)], env=env, capture_output=True,
                         text=True, timeout=120, cwd=data_dir.parent)
    assert out.returncode == 0, out.stderr
    return out.stdout


def drift(a: dict, b: dict) -> list[str]:
    """Human-readable differences between two :func:`store.schema.describe` results."""
    out = [f"table {t} only on {'sqlite' if t in a else 'postgresql'}" for t in sorted(set(a) ^ set(b))]
    for t in sorted(set(a) & set(b)):
        for f in ("columns", "primary_key", "unique", "foreign_keys", "checks", "indexes"):
            if getattr(a[t], f) != getattr(b[t], f):
                out.append(f"{t}.{f}: sqlite {getattr(a[t], f)} != postgresql {getattr(b[t], f)}")
    return out


def test_calsvc_migrate_gives_one_schema_on_both_backends(tmp_path: Path, pg_database: str) -> None:
    pg = pg_database + "?schema=drift_cli"
    assert "applied" in _calsvc_migrate(tmp_path / "sq", None)
    assert "applied" in _calsvc_migrate(tmp_path / "pg", pg)
    assert "up to date" in _calsvc_migrate(tmp_path / "pg", pg)  # idempotent on PostgreSQL too
    s, p = connect(tmp_path / "sq" / "calsvc.sqlite3"), connect(pg)
    try:
        a, b = describe(s), describe(p)
        assert len(a) >= 14 and "jobs" in a
        assert drift(a, b) == []
        # procrastinate keeps its own tables in the same database (contract)
        names = {r[0] for r in p.execute("SELECT table_name FROM information_schema.tables"
                                         " WHERE table_schema = current_schema()")}
        assert "procrastinate_jobs" in names and "jobs" in names
    finally:
        s.close()
        p.close()


def test_drift_is_detected(tmp_path: Path, pg_database: str) -> None:
    """A PostgreSQL-only variant of a migration that loses an index and a
    CHECK is reported, column by column (the comparison can fail)."""
    d = tmp_path / "migs"
    shutil.copytree(MIGRATIONS_DIR, d, ignore=shutil.ignore_patterns("postgresql"))
    n = len(list(d.glob("*.sql"))) + 1
    (d / f"{n:04d}_extra.sql").write_text(
        "CREATE TABLE extra (id TEXT PRIMARY KEY, n INTEGER NOT NULL CHECK (n >= 0));\n"
        "CREATE INDEX extra_n ON extra (n);\n")
    (d / "postgresql").mkdir()
    (d / "postgresql" / f"{n:04d}_extra.sql").write_text("CREATE TABLE extra (id TEXT PRIMARY KEY, n BIGINT);\n")
    s, p = connect(tmp_path / "s.sqlite3"), connect(pg_database + "?schema=drift_detect")
    try:
        migrate(s, d)
        migrate(p, d)
        found = drift(describe(s), describe(p))
    finally:
        s.close()
        p.close()
    assert any(x.startswith("extra.columns") for x in found), found
    assert any(x.startswith("extra.checks") for x in found), found
    assert any(x.startswith("extra.indexes") for x in found), found
    assert not any(x.startswith("jobs.") for x in found), found


# SQLite-only SQL that has a standard (or PostgreSQL-compatible) spelling; see docs/postgresql.md
NOT_PORTABLE = {
    r"\bINSERT\s+OR\s+(IGNORE|REPLACE)\b": "use INSERT ... ON CONFLICT (...) DO NOTHING / DO UPDATE",
    r"\bREPLACE\s+INTO\b": "use INSERT ... ON CONFLICT (...) DO UPDATE",
    r"\bIFNULL\s*\(": "use COALESCE",
    r"\b(datetime|strftime|julianday|unixepoch)\s*\(": "pass times in as Unix seconds from Python",
    r"\bgroup_concat\s*\(": "aggregate in Python",
    r"\blast_insert_rowid\s*\(": "use RETURNING",
    r"\bjson_(extract|each|set)\s*\(": "decode JSON in Python",
    r"\browid\b": "use the table's key",
    r"\bGLOB\b": "use LIKE",
    r"\bPRAGMA\b": "PRAGMAs belong to store/db.py (connections) only",
    r"\bsqlite_master\b": "schema introspection belongs to store/schema.py",
    r"\b(BLOB|DATETIME)\b": "use TEXT / REAL (Unix seconds)",
}
# where dialect-specific SQL is the point
DIALECT_FILES = {"store/db.py", "store/schema.py", "store/backup.py"}


def _sql_literals(src: str) -> list[str]:
    return [m.group(0) for m in re.finditer(r"(?s)(\"\"\"|'''|\"|').*?\1", src)
            if re.search(r"\b(SELECT|INSERT|UPDATE|DELETE|CREATE|ALTER)\b", m.group(0))]


def test_queries_and_migrations_use_portable_sql() -> None:
    bad: list[str] = []
    for pkg in ("store", "worker", "service", "report"):
        for f in sorted((REPO / pkg).rglob("*.py")):
            rel = f.relative_to(REPO).as_posix()
            if rel in DIALECT_FILES:
                continue
            for lit in _sql_literals(f.read_text()):
                bad += [f"{rel}: {lit[:60]!r}: {why}" for pat, why in NOT_PORTABLE.items()
                        if re.search(pat, lit, flags=re.IGNORECASE)]
    for f in sorted(MIGRATIONS_DIR.glob("*.sql")):
        text = "\n".join(l.split("--", 1)[0] for l in f.read_text().splitlines())
        bad += [f"{f.name}: {why}" for pat, why in NOT_PORTABLE.items() if re.search(pat, text, flags=re.IGNORECASE)]
    assert bad == [], "\n".join(bad)


@pytest.mark.parametrize("sql", ["INSERT OR IGNORE INTO blobs VALUES (?)", "SELECT IFNULL(a, 0) FROM t",
                                 "SELECT rowid FROM jobs"])
def test_portability_check_catches(sql: str) -> None:
    assert any(re.search(p, sql, flags=re.IGNORECASE) for p in NOT_PORTABLE)


def test_tests_reach_the_database_through_the_store() -> None:
    """A test opening sqlite3 on a data dir's file would test SQLite only on a
    PostgreSQL run: tests use store.db.connect_data_dir / open_data_dir."""
    bad = []
    for f in sorted((REPO / "tests").rglob("*.py")):
        text = f.read_text()
        for m in re.finditer(r"sqlite3\.connect\(", text):
            line = text[: m.start()].count("\n") + 1
            bad.append(f"{f.relative_to(REPO)}:{line}")
    assert bad == [], "use store.db.connect_data_dir(data_dir) instead of sqlite3.connect: " + ", ".join(bad)
