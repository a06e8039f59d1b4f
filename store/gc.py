"""Garbage collection of blob files no row references (left by failed
uploads or crashed workers: harmless, but they take disk space)."""
from __future__ import annotations

import time
from dataclasses import dataclass

from store.blobs import BlobStore
from store.db import Conn, write_tx
from store.results import referenced_blobs


@dataclass(frozen=True)
class GcReport:
    files_removed: int
    bytes_removed: int
    rows_removed: int
    tmp_removed: int


def collect_garbage(conn: Conn, blobs: BlobStore, *, older_than_seconds: float = 3600.0,
                    now: float | None = None) -> GcReport:
    """Remove unreferenced blob files (and ``blobs`` rows) and stale temp
    files, all older than ``older_than_seconds`` -- the age guard spares
    blobs an upload in flight has written but not yet committed."""
    now = time.time() if now is None else now
    cutoff = now - older_than_seconds
    with write_tx(conn):
        keep = referenced_blobs(conn)
        rows = conn.execute("DELETE FROM blobs WHERE created_at < ? AND sha256 NOT IN "
                            "(SELECT sha256 FROM job_inputs UNION SELECT sha256 FROM result_models"
                            " UNION SELECT report_sha256 FROM results WHERE report_sha256 IS NOT NULL"
                            " UNION SELECT corners_sha256 FROM results WHERE corners_sha256 IS NOT NULL"
                            " UNION SELECT report_inputs_sha256 FROM results WHERE report_inputs_sha256 IS NOT NULL"
                            " UNION SELECT sha256 FROM capture_frames)",
                            (cutoff,)).rowcount
    files = nbytes = 0
    for sha in blobs.all_digests() - keep:
        p = blobs.path(sha)
        try:
            st = p.stat()
            if st.st_mtime < cutoff:
                p.unlink()
                files += 1
                nbytes += st.st_size
        except FileNotFoundError:
            pass
    tmp = 0
    if blobs.tmp_dir.is_dir():
        for p in blobs.tmp_dir.iterdir():
            try:
                if p.stat().st_mtime < cutoff:
                    p.unlink()
                    tmp += 1
            except FileNotFoundError:
                pass
    return GcReport(files, nbytes, rows, tmp)
