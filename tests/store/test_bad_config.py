"""Bad database configuration is a clear error at start (exit 2, one line
saying what is wrong) and writes nothing: an unreachable or malformed
CALSVC_DATABASE_URL, a user the server does not know, a database that does not exist, a database at an older
schema than the code (for `calsvc serve`, `worker`, `keys`)."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from store.db import DatabaseConfigError, connect
from store.migrate import MIGRATIONS_DIR, applied_versions, migrate

CALSVC = Path(sys.executable).with_name("calsvc")


def _run(args: list[str], url: str, cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    env = {**os.environ, "CALSVC_DATABASE_URL": url}
    return subprocess.run([str(CALSVC), *args], env=env, capture_output=True, text=True, timeout=timeout, cwd=cwd)


@pytest.mark.parametrize("url, says", [
    ("postgresql://postgres@127.0.0.1:1/calsvc", "cannot connect to postgresql://postgres@127.0.0.1:1/calsvc"),
    ("mysql://root@127.0.0.1/calsvc", "must be sqlite:// or postgresql://"),
    # the right server, a wrong user: the server's own reason, said at start
    ("postgresql://calsvc_no_such_role@127.0.0.1:5432/postgres", 'role "calsvc_no_such_role" does not exist'),
])
def test_unreachable_or_malformed_url(tmp_path: Path, url: str, says: str) -> None:
    for cmd in (["migrate"], ["worker"], ["keys", "list"]):
        r = _run([*cmd, "--data-dir", str(tmp_path / "d")], url, tmp_path)
        assert r.returncode == 2, (cmd, r.returncode, r.stderr[-2000:])
        assert says in r.stderr and "Traceback" not in r.stderr, (cmd, r.stderr[-2000:])
    assert not (tmp_path / "d" / "calsvc.sqlite3").exists()  # no fallback to a local database


def test_refused_connection_fails_fast() -> None:
    t0 = time.monotonic()
    with pytest.raises(DatabaseConfigError, match="Connection refused"):
        connect("postgresql://postgres@127.0.0.1:1/calsvc")
    assert time.monotonic() - t0 < 5  # no pool retrying for its whole timeout


def test_serve_with_unreachable_database_exits_at_start(tmp_path: Path) -> None:
    r = _run(["serve", "--data-dir", str(tmp_path / "d"), "--port", "0", "--workers", "1"],
             "postgresql://postgres@127.0.0.1:1/calsvc", tmp_path)
    assert r.returncode == 2 and "cannot connect to" in r.stderr, r.stderr[-2000:]


def test_missing_database(tmp_path: Path, pg_database: str) -> None:
    url = pg_database.rsplit("/", 1)[0] + "/calsvc_no_such_db"
    r = _run(["migrate", "--data-dir", str(tmp_path / "d")], url, tmp_path)
    assert r.returncode == 2 and 'database "calsvc_no_such_db" does not exist' in r.stderr, r.stderr[-2000:]


def test_older_schema_refused_without_writes(tmp_path: Path, pg_database: str) -> None:
    """A database migrated by older code (only 0001): worker, serve and keys
    refuse to start and name the fix; nothing is written; `calsvc migrate`
    then brings it up to date and the worker check passes."""
    url = pg_database + "?schema=older_schema"
    old = tmp_path / "old_migrations"
    old.mkdir()
    shutil.copy(MIGRATIONS_DIR / "0001_init.sql", old)
    conn = connect(url)
    try:
        assert migrate(conn, old) == [1]
    finally:
        conn.close()
    for cmd in (["worker"], ["keys", "create", "--scope", "admin"],
                ["serve", "--port", "0", "--workers", "0"]):
        r = _run([*cmd, "--data-dir", str(tmp_path / "d")], url, tmp_path)
        assert r.returncode == 2, (cmd, r.stderr[-2000:])
        assert "older than this code" in r.stderr and "calsvc migrate" in r.stderr, (cmd, r.stderr[-2000:])
    conn = connect(url)
    try:
        assert applied_versions(conn) == {1}
        assert conn.execute("SELECT COUNT(*) FROM workers").fetchone()[0] == 0
        assert conn.execute("SELECT to_regclass('api_keys')").fetchone()[0] is None
    finally:
        conn.close()
    r = _run(["migrate", "--data-dir", str(tmp_path / "d")], url, tmp_path)
    assert r.returncode == 0 and "applied" in r.stdout, r.stderr[-2000:]
    conn = connect(url)
    try:
        assert len(applied_versions(conn)) == len(list(MIGRATIONS_DIR.glob("*.sql")))
        assert conn.execute("SELECT to_regclass('procrastinate_jobs')").fetchone()[0] is not None
    finally:
        conn.close()
