"""Online, consistent backup of a data dir, and restore into a fresh one.

Backup (safe while the server and workers run):

1. the database is copied with SQLite's online backup API in ONE step, i.e.
   inside one read transaction: a consistent snapshot even with WAL writers
   going on (they are not blocked; the copy sees the last committed state);
2. every blob file the snapshot references (job inputs, models, reports,
   corners; see :func:`store.results.referenced_blobs`) is copied and its
   sha256 re-checked on the way. Blobs are content-addressed and immutable,
   so copying them after the snapshot is consistent with it;
3. ``secrets/`` (the report-link key) is copied, and ``MANIFEST.json`` is
   written last (a backup without it is incomplete).

Restore (server stopped): into a data dir without a database: database,
blobs (re-verified), secrets; then ``PRAGMA integrity_check`` and pending
migrations (a backup of an older schema is brought up to date).
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import sqlite3
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from store.blobs import CHUNK, BlobStore
from store.db import DB_FILENAME, connect, database_url, db_path
from store.migrate import applied_versions, migrate
from store.results import referenced_blobs

MANIFEST = "MANIFEST.json"
FORMAT = "calsvc-backup-1"


class BackupError(Exception):
    pass


@dataclass(frozen=True)
class BackupReport:
    dest: str
    jobs: int
    results: int
    blobs: int
    blob_bytes: int
    db_bytes: int
    schema_version: int
    seconds: float


def backup_data_dir(data_dir: Path | str, dest: Path | str) -> BackupReport:
    """Back ``data_dir`` up into the new or empty directory ``dest``."""
    t0 = time.monotonic()
    data_dir, dest = Path(data_dir), Path(dest)
    _sqlite_only(data_dir)
    src_db = db_path(data_dir)
    if not src_db.is_file():
        raise BackupError(f"no database in {data_dir}")
    if dest.exists() and any(dest.iterdir()):
        raise BackupError(f"{dest} is not empty")
    dest.mkdir(parents=True, exist_ok=True)
    tmp_db = dest / (DB_FILENAME + ".partial")
    src = sqlite3.connect(str(src_db), timeout=10)
    try:
        out = sqlite3.connect(str(tmp_db))
        try:
            src.backup(out)  # pages=-1: the whole database in one step = one consistent snapshot
        finally:
            out.close()
    finally:
        src.close()
    os.replace(tmp_db, dest / DB_FILENAME)
    snap = sqlite3.connect(str(dest / DB_FILENAME))
    snap.row_factory = sqlite3.Row
    try:
        if snap.execute("PRAGMA integrity_check").fetchone()[0] != "ok":
            raise BackupError("the database snapshot fails PRAGMA integrity_check")
        needed = referenced_blobs(snap)
        jobs = snap.execute("SELECT COUNT(*) FROM jobs").fetchone()[0]
        results = snap.execute("SELECT COUNT(*) FROM results").fetchone()[0]
        version = max(applied_versions(snap), default=0)
    finally:
        snap.close()
    src_blobs, dst_blobs = BlobStore(data_dir / "blobs"), BlobStore(dest / "blobs")
    nbytes = 0
    for sha in sorted(needed):
        nbytes += _copy_blob(src_blobs, dst_blobs, sha)
    if (data_dir / "secrets").is_dir():
        shutil.copytree(data_dir / "secrets", dest / "secrets")
    shutil.rmtree(dst_blobs.tmp_dir, ignore_errors=True)
    rep = BackupReport(str(dest), jobs, results, len(needed), nbytes, (dest / DB_FILENAME).stat().st_size,
                       version, round(time.monotonic() - t0, 3))
    manifest = {"format": FORMAT, "created_at": time.time(), **asdict(rep),
                "db_sha256": _file_sha256(dest / DB_FILENAME)}
    _write_atomic(dest / MANIFEST, json.dumps(manifest, indent=2).encode())
    return rep


@dataclass(frozen=True)
class RestoreReport:
    data_dir: str
    jobs: int
    results: int
    blobs: int
    migrated: list[int]


def restore_data_dir(src: Path | str, data_dir: Path | str) -> RestoreReport:
    """Restore the backup ``src`` into ``data_dir``, which must hold no
    database yet (stop the server first; move the old data dir away)."""
    src, data_dir = Path(src), Path(data_dir)
    try:
        manifest = json.loads((src / MANIFEST).read_text())
    except (OSError, ValueError) as e:
        raise BackupError(f"{src} is not a complete backup ({MANIFEST}: {e})") from None
    if manifest.get("format") != FORMAT:
        raise BackupError(f"{src}: unknown backup format {manifest.get('format')!r}")
    if _file_sha256(src / DB_FILENAME) != manifest["db_sha256"]:
        raise BackupError(f"{src / DB_FILENAME} does not match the manifest (damaged backup)")
    _sqlite_only(data_dir)
    target = db_path(data_dir)
    if target.exists() or target.with_name(target.name + "-wal").exists():
        raise BackupError(f"{data_dir} already holds a database; restore into a fresh data dir")
    data_dir.mkdir(parents=True, exist_ok=True)
    src_blobs, dst_blobs = BlobStore(src / "blobs"), BlobStore(data_dir / "blobs")
    # check the database copy before anything is installed
    tmp = target.with_name(target.name + ".partial")
    shutil.copyfile(src / DB_FILENAME, tmp)
    _fsync(tmp)
    check = sqlite3.connect(str(tmp))
    try:
        if check.execute("PRAGMA integrity_check").fetchone()[0] != "ok":
            raise BackupError("the backed-up database fails PRAGMA integrity_check")
        needed = referenced_blobs(check)
    finally:
        check.close()
    try:
        missing = sorted(sha for sha in needed if not src_blobs.exists(sha))
        if missing:
            raise BackupError(f"{len(missing)} referenced blob(s) missing from the backup, e.g. {missing[0]}")
        n = 0
        for sha in sorted(src_blobs.all_digests()):
            _copy_blob(src_blobs, dst_blobs, sha)
            n += 1
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    if (src / "secrets").is_dir():
        shutil.copytree(src / "secrets", data_dir / "secrets", dirs_exist_ok=True)
    shutil.rmtree(dst_blobs.tmp_dir, ignore_errors=True)
    os.replace(tmp, target)
    conn = connect(target)
    try:
        migrated = migrate(conn)
        jobs = conn.execute("SELECT COUNT(*) FROM jobs").fetchone()[0]
        results = conn.execute("SELECT COUNT(*) FROM results").fetchone()[0]
    finally:
        conn.close()
    return RestoreReport(str(data_dir), jobs, results, n, migrated)


def _copy_blob(src: BlobStore, dst: BlobStore, sha: str) -> int:
    """Copy one blob, re-hashing it; returns its size. BackupError if it is
    missing or its content no longer matches its name."""
    path = src.path(sha)
    if not path.is_file():
        raise BackupError(f"blob {sha} is referenced but missing from {src.root}")
    tmp = dst.new_tmp_path()
    h = hashlib.sha256()
    size = 0
    with open(path, "rb") as fin, open(tmp, "wb") as fout:
        while chunk := fin.read(CHUNK):
            h.update(chunk)
            fout.write(chunk)
            size += len(chunk)
        fout.flush()
        os.fsync(fout.fileno())
    if h.hexdigest() != sha:
        tmp.unlink(missing_ok=True)
        raise BackupError(f"blob {sha} is damaged (its content hashes to {h.hexdigest()})")
    dst.adopt(tmp, sha)
    return size


def _file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(CHUNK):
            h.update(chunk)
    return h.hexdigest()


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".partial")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _sqlite_only(data_dir: Path) -> None:
    if not database_url(data_dir).startswith("sqlite:"):
        raise BackupError("calsvc backup/restore handle the embedded SQLite store; on PostgreSQL back the"
                          " database up with pg_dump and the blob directory with a file copy (README)")
