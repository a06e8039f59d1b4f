"""The only package that speaks SQL: connections (db), migrations (migrate),
content-addressed files (blobs), jobs, results and worker rows."""
from __future__ import annotations

import os
from pathlib import Path

from store.blobs import BlobStore
from store.db import Conn, connect, connect_data_dir, database_url, db_path, dialect, write_tx
from store.migrate import applied_versions, check_schema, migrate

BLOB_DIR_ENV = "CALSVC_BLOB_DIR"


def blob_dir(data_dir: Path | str) -> Path:
    """Where the blobs of ``data_dir`` live: ``CALSVC_BLOB_DIR`` if set (a
    directory every host mounts), else ``<data_dir>/blobs``."""
    env = os.environ.get(BLOB_DIR_ENV, "").strip()
    return Path(env) if env else Path(data_dir) / "blobs"


def open_data_dir(data_dir: Path | str, *, apply_migrations: bool = True,
                  require_schema: bool = False) -> tuple[Conn, BlobStore]:
    """Connect to DATA_DIR's database (:func:`store.db.database_url`) and its
    blob store. apply_migrations: migrate first -- on PostgreSQL only a new,
    empty database; one at an older schema raises SchemaMismatch (several
    hosts share it: upgrading is `calsvc migrate`'s job, README). require_schema
    (without migrating): SchemaMismatch unless every migration is applied. A
    database that cannot be reached raises DatabaseConfigError."""
    data_dir = Path(data_dir)
    data_dir.mkdir(parents=True, exist_ok=True)
    conn = connect_data_dir(data_dir)
    try:
        if apply_migrations and dialect(conn) == "postgresql" and applied_versions(conn):
            check_schema(conn)
        elif apply_migrations:
            migrate(conn)
        elif require_schema:
            check_schema(conn)
    except BaseException:
        conn.close()
        raise
    return conn, BlobStore(blob_dir(data_dir))


__all__ = ["BlobStore", "blob_dir", "connect", "connect_data_dir", "database_url", "db_path", "write_tx",
           "migrate", "open_data_dir"]
