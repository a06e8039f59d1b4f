"""Batch jobs (migration fleet): a batch groups many jobs made by one request,
re-runs of stored calibrations chosen by a filter or one job per folder of
an uploaded archive. Its progress is read from its jobs' states."""
from __future__ import annotations

import json
import time
import uuid
from dataclasses import dataclass
from typing import Any

from store.db import Conn, write_tx


@dataclass(frozen=True)
class Batch:
    id: str
    kind: str  # "rerun" | "archive"
    station: str | None
    request: dict[str, Any]
    created_at: float


@dataclass(frozen=True)
class BatchJob:
    job_id: str
    position: int
    source_id: str | None
    label: str
    status: str
    created_at: float


def create_batch(conn: Conn, kind: str, station: str | None, request: dict[str, Any],
                 now: float | None = None) -> str:
    now = time.time() if now is None else now
    batch_id = uuid.uuid4().hex
    with write_tx(conn):
        conn.execute("INSERT INTO batches (id, kind, station, request, created_at) VALUES (?, ?, ?, ?, ?)",
                     (batch_id, kind, station, json.dumps(request), now))
    return batch_id


def add_batch_jobs(conn: Conn, batch_id: str, jobs: list[tuple[str, str | None, str]],
                   start: int = 0) -> None:
    """Record (job id, source calibration id or None, label) rows in order."""
    with write_tx(conn):
        for i, (job_id, source, label) in enumerate(jobs):
            conn.execute("INSERT INTO batch_jobs (batch_id, job_id, position, source_id, label) VALUES (?, ?, ?, ?, ?)",
                         (batch_id, job_id, start + i, source, label))


def get_batch(conn: Conn, batch_id: str) -> Batch | None:
    row = conn.execute("SELECT * FROM batches WHERE id = ?", (batch_id,)).fetchone()
    return None if row is None else _batch(row)


def list_batches(conn: Conn, station: str | None = None, limit: int = 50) -> list[Batch]:
    """Newest first; only ``station``'s when given."""
    sql = "SELECT * FROM batches" + (" WHERE station = ?" if station is not None else "")
    args: list[Any] = [station] if station is not None else []
    return [_batch(r) for r in conn.execute(sql + " ORDER BY created_at DESC, id DESC LIMIT ?", (*args, limit))]


def batch_jobs(conn: Conn, batch_id: str) -> list[BatchJob]:
    rows = conn.execute("SELECT b.job_id, b.position, b.source_id, b.label, j.status, j.created_at FROM batch_jobs b"
                        " JOIN jobs j ON j.id = b.job_id WHERE b.batch_id = ? ORDER BY b.position", (batch_id,))
    return [BatchJob(r[0], r[1], r[2], r[3], r[4], r[5]) for r in rows]


def batch_counts(conn: Conn, batch_ids: list[str]) -> dict[str, dict[str, int]]:
    """batch id -> {status: count} of its jobs."""
    out: dict[str, dict[str, int]] = {b: {} for b in batch_ids}
    if not batch_ids:
        return out
    rows = conn.execute("SELECT b.batch_id, j.status, COUNT(*) FROM batch_jobs b JOIN jobs j ON j.id = b.job_id"
                        f" WHERE b.batch_id IN ({', '.join('?' * len(batch_ids))}) GROUP BY b.batch_id, j.status",
                        batch_ids)
    for bid, status, n in rows:
        out[bid][status] = int(n)
    return out


def rerun_candidates(conn: Conn, *, station: str | None, since: float | None, until: float | None,
                     serials: list[str] | None, limit: int) -> list[str]:
    """Ids of succeeded calibration jobs (not re-runs themselves) matching
    the filter, oldest first, at most ``limit`` + 1 (so a caller can tell
    the filter matched too many)."""
    where = ["j.status = 'succeeded'", "j.kind = 'calibration'", "j.parent_id IS NULL"]
    args: list[Any] = []
    if station is not None:
        where.append("f.station = ?")
        args.append(station)
    if since is not None:
        where.append("f.created_at >= ?")
        args.append(since)
    if until is not None:
        where.append("f.created_at < ?")
        args.append(until)
    if serials:
        where.append(f"f.serial IN ({', '.join('?' * len(serials))})")
        args += serials
    sql = ("SELECT f.job_id, MIN(f.created_at) AS t FROM camera_figures f JOIN jobs j ON j.id = f.job_id WHERE "
           + " AND ".join(where) + " GROUP BY f.job_id ORDER BY t, f.job_id LIMIT ?")
    return [r[0] for r in conn.execute(sql, (*args, limit + 1))]


def _batch(row: Any) -> Batch:
    return Batch(row["id"], row["kind"], row["station"], json.loads(row["request"]), row["created_at"])


def batch_size(conn: Conn, batch_id: str) -> int:
    return int(conn.execute("SELECT COUNT(*) FROM batch_jobs WHERE batch_id = ?", (batch_id,)).fetchone()[0])
