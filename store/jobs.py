"""Job rows: creation (with their inputs, in one transaction), reads and
listing, and the worker side of the lifecycle (claim, heartbeat, progress,
fail, release, reconcile expired leases).

States: queued -> running -> succeeded | failed | cancelled. ``attempts``
counts claims; a job whose lease expires goes back to queued until
``max_attempts`` claims were used, then it fails with ``worker_lost``.
Every worker-side write is conditional on (worker_id, attempt) still owning
the job, so a worker that lost its lease cannot overwrite its successor.
"""
from __future__ import annotations

import base64
import json
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from store.db import Conn, write_batch, write_tx
from store.queue import defer

TERMINAL = ("succeeded", "failed", "cancelled")
STATUSES = ("queued", "running") + TERMINAL


class IdempotencyConflict(Exception):
    """The Idempotency-Key was used before with a different request."""

    def __init__(self, job_id: str) -> None:
        super().__init__(f"idempotency key already used for job {job_id} with a different request")
        self.job_id = job_id


@dataclass(frozen=True)
class NewInput:
    """One uploaded file already stored as blob ``sha256``."""

    camera: int
    idx: int
    kind: str  # "image" | "corners"
    name: str
    sha256: str
    size_bytes: int
    width: int | None = None
    height: int | None = None


@dataclass
class NewJob:
    mode: str
    input_kind: str
    config: dict[str, Any]
    inputs: list[NewInput]
    station: str | None = None
    camera_serials: list[str] = field(default_factory=list)
    max_attempts: int = 3
    idempotency_scope: str = ""
    idempotency_key: str | None = None
    request_sha256: str | None = None


@dataclass(frozen=True)
class JobRecord:
    id: str
    status: str
    mode: str
    input_kind: str
    config: dict[str, Any]
    station: str | None
    attempts: int
    max_attempts: int
    worker_id: str | None
    lease_expires_at: float | None
    progress_stage: str | None
    progress_done: int | None
    progress_total: int | None
    error_code: str | None
    error_message: str | None
    error_detail: Any
    created_at: float
    updated_at: float
    started_at: float | None
    finished_at: float | None
    camera_serials: list[str]
    kind: str = "calibration"  # 'calibration' | 'stereo_error_model' | 'selfcal' (migration 0003)
    parent_id: str | None = None  # the calibration a follow-up job or a re-run came from

    @property
    def terminal(self) -> bool:
        return self.status in TERMINAL


def new_job_id() -> str:
    return uuid.uuid4().hex


def create_job(conn: Conn, job: NewJob, now: float | None = None) -> tuple[str, bool]:
    """Insert the job, its inputs (and their blob rows) and camera serials in
    ONE transaction. Returns (job id, created). With an idempotency key seen
    before: the earlier job's id and created=False if the request digest
    matches, else IdempotencyConflict. The blob files must already exist."""
    now = time.time() if now is None else now
    job_id = new_job_id()
    with write_tx(conn):
        if job.idempotency_key is not None:
            row = conn.execute(
                "SELECT id, request_sha256 FROM jobs WHERE idempotency_scope = ? AND idempotency_key = ?",
                (job.idempotency_scope, job.idempotency_key)).fetchone()
            if row is not None:
                if row["request_sha256"] != job.request_sha256:
                    raise IdempotencyConflict(row["id"])
                return row["id"], False
        conn.execute(
            "INSERT INTO jobs (id, status, mode, input_kind, config, station, idempotency_scope,"
            " idempotency_key, request_sha256, max_attempts, created_at, updated_at)"
            " VALUES (?, 'queued', ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (job_id, job.mode, job.input_kind, json.dumps(job.config), job.station,
             job.idempotency_scope, job.idempotency_key, job.request_sha256, job.max_attempts, now, now))
        insert_inputs(conn, job_id, job.inputs, job.camera_serials, now)
        defer(conn, job_id, "calibration", None)
    return job_id, True


def create_jobs(conn: Conn, jobs: list[tuple[NewJob, float]]) -> list[str]:
    """Bulk import: insert (job, creation time) pairs without idempotency
    keys in ONE transaction; their ids in order."""
    ids = []
    with write_tx(conn):
        for job, now in jobs:
            job_id = new_job_id()
            conn.execute(
                "INSERT INTO jobs (id, status, mode, input_kind, config, station, idempotency_scope,"
                " max_attempts, created_at, updated_at) VALUES (?, 'queued', ?, ?, ?, ?, '', ?, ?, ?)",
                (job_id, job.mode, job.input_kind, json.dumps(job.config), job.station, job.max_attempts, now, now))
            insert_inputs(conn, job_id, job.inputs, job.camera_serials, now)
            defer(conn, job_id, "calibration", None)
            ids.append(job_id)
    return ids


def insert_inputs(conn: Conn, job_id: str, inputs: list[NewInput], camera_serials: list[str],
                  now: float) -> None:
    """Inside the caller's write transaction: a new job's input rows (and
    their blob rows) and camera serials."""
    for inp in inputs:
        conn.execute("INSERT INTO blobs (sha256, size_bytes, created_at) VALUES (?, ?, ?)"
                     " ON CONFLICT (sha256) DO NOTHING", (inp.sha256, inp.size_bytes, now))
        conn.execute(
            "INSERT INTO job_inputs (job_id, camera, idx, kind, name, sha256, size_bytes, width, height)"
            " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (job_id, inp.camera, inp.idx, inp.kind, inp.name, inp.sha256, inp.size_bytes, inp.width, inp.height))
    for cam, serial in enumerate(camera_serials):
        conn.execute("INSERT INTO job_cameras (job_id, camera, serial) VALUES (?, ?, ?)", (job_id, cam, serial))


def job_status(conn: Conn, job_id: str) -> str | None:
    """The job's status (None: no such job)."""
    row = conn.execute("SELECT status FROM jobs WHERE id = ?", (job_id,)).fetchone()
    return None if row is None else str(row[0])


def get_job(conn: Conn, job_id: str) -> JobRecord | None:
    row = conn.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone()
    return None if row is None else _job(conn, row)


def list_jobs(conn: Conn, *, station: str | None = None, camera_serial: str | None = None,
              limit: int = 50, cursor: str | None = None, statuses: list[str] | None = None,
              since: float | None = None, until: float | None = None, verdict: str | None = None,
              result_filter: Callable[[dict[str, Any]], bool] | None = None) -> tuple[list[JobRecord], str | None]:
    """Jobs newest first, filtered; returns (page, next cursor or None).
    ``cursor`` is the opaque string a previous page returned (ValueError if
    malformed). statuses: any of these; since / until: created_at >= since
    and < until (Unix seconds); verdict: "pass" / "fail", the job verdict
    of its figures rows (store.figures). result_filter: keep only succeeded jobs whose
    result document it accepts (applied here, page by page, so the cursor
    stays exact)."""
    where: list[str] = []
    args: list[Any] = []
    if station is not None:
        where.append("station = ?")
        args.append(station)
    if camera_serial is not None:
        where.append("id IN (SELECT job_id FROM job_cameras WHERE serial = ?)")
        args.append(camera_serial)
    if statuses:
        where.append(f"status IN ({', '.join('?' * len(statuses))})")
        args += list(statuses)
    if verdict is not None:
        # correlated EXISTS on the figures primary key: the newest-first scan stops at the page size
        where.append("status = 'succeeded' AND EXISTS (SELECT 1 FROM camera_figures f WHERE f.job_id = jobs.id"
                     " AND f.job_verdict = ?)")
        args.append(verdict)
    if result_filter is not None:
        where.append("status = 'succeeded'")
    if since is not None:
        where.append("created_at >= ?")
        args.append(since)
    if until is not None:
        where.append("created_at < ?")
        args.append(until)
    c_time: float | None = None
    c_id: str | None = None
    if cursor:
        c_time, c_id = decode_cursor(cursor)
    page: list[JobRecord] = []
    more = False
    while True:
        w, a = list(where), list(args)
        if c_time is not None:
            w.append("(created_at < ? OR (created_at = ? AND id < ?))")
            a += [c_time, c_time, c_id]
        sql = "SELECT * FROM jobs" + (" WHERE " + " AND ".join(w) if w else "")
        sql += " ORDER BY created_at DESC, id DESC LIMIT ?"
        rows = conn.execute(sql, (*a, limit + 1)).fetchall()
        if result_filter is not None:
            docs = result_documents(conn, [r["id"] for r in rows])
            kept = [r for r in rows if r["id"] in docs and result_filter(docs[r["id"]])]
        else:
            kept = list(rows)
        for r in kept:
            if len(page) == limit:
                more = True
                break
            page.append(_job(conn, r))
        if more or len(rows) <= limit:
            break
        c_time, c_id = rows[-1]["created_at"], rows[-1]["id"]
    nxt = encode_cursor(page[-1].created_at, page[-1].id) if more and page else None
    return page, nxt


def result_documents(conn: Conn, job_ids: list[str]) -> dict[str, dict[str, Any]]:
    """job id -> its result document, for those of ``job_ids`` that have one."""
    out: dict[str, dict[str, Any]] = {}
    for i in range(0, len(job_ids), 500):
        chunk = job_ids[i:i + 500]
        rows = conn.execute(f"SELECT job_id, document FROM results WHERE job_id IN ({', '.join('?' * len(chunk))})",
                            chunk).fetchall()
        out.update({r["job_id"]: json.loads(r["document"]) for r in rows})
    return out


def result_model_cameras(conn: Conn, job_ids: list[str]) -> dict[str, list[int]]:
    """job id -> the cameras it has model files for (jobs without any left out)."""
    out: dict[str, list[int]] = {}
    for i in range(0, len(job_ids), 500):
        chunk = job_ids[i:i + 500]
        rows = conn.execute("SELECT job_id, camera FROM result_models WHERE job_id IN"
                            f" ({', '.join('?' * len(chunk))}) ORDER BY job_id, camera", chunk).fetchall()
        for r in rows:
            out.setdefault(r["job_id"], []).append(int(r["camera"]))
    return out


def encode_cursor(created_at: float, job_id: str) -> str:
    return base64.urlsafe_b64encode(f"{created_at!r}|{job_id}".encode()).decode().rstrip("=")


def decode_cursor(cursor: str) -> tuple[float, str]:
    try:
        raw = base64.urlsafe_b64decode(cursor + "=" * (-len(cursor) % 4)).decode()
        t, job_id = raw.split("|", 1)
        return float(t), job_id
    except ValueError:  # bad base64, bad UTF-8, no '|', not a number
        raise ValueError(f"malformed cursor {cursor!r}") from None


@dataclass(frozen=True)
class JobInput:
    camera: int
    idx: int
    kind: str
    name: str
    sha256: str
    size_bytes: int
    width: int | None
    height: int | None


def job_inputs(conn: Conn, job_id: str) -> list[JobInput]:
    """The job's files, by camera then upload order."""
    rows = conn.execute("SELECT camera, idx, kind, name, sha256, size_bytes, width, height FROM job_inputs"
                        " WHERE job_id = ? ORDER BY camera, idx", (job_id,)).fetchall()
    return [JobInput(**dict(r)) for r in rows]


def progress_history(conn: Conn, job_id: str) -> list[dict[str, Any]]:
    rows = conn.execute("SELECT attempt, stage, done, total, at FROM job_progress WHERE job_id = ?"
                        " ORDER BY id", (job_id,)).fetchall()
    return [dict(r) for r in rows]


# ---- worker side ---------------------------------------------------------

@dataclass(frozen=True)
class Claim:
    """A job claimed by a worker; (job_id, worker_id, attempt) is the lease token."""

    job_id: str
    worker_id: str
    attempt: int
    mode: str
    input_kind: str
    config: dict[str, Any]
    kind: str = "calibration"  # what the job computes (jobs.kind)
    parent_id: str | None = None  # the stored calibration a follow-up job starts from


def claim_job(conn: Conn, worker_id: str, lease_seconds: float,
              now: float | None = None) -> Claim | None:
    """Atomically take the oldest queued job (one UPDATE ... RETURNING)."""
    now = time.time() if now is None else now
    with write_tx(conn):
        row = conn.execute(
            "UPDATE jobs SET status = 'running', worker_id = ?, attempts = attempts + 1,"
            " lease_expires_at = ?, started_at = COALESCE(started_at, ?), updated_at = ?,"
            " error_code = NULL, error_message = NULL, error_detail = NULL"
            " WHERE id = (SELECT id FROM jobs WHERE status = 'queued' ORDER BY created_at, id LIMIT 1)"
            " RETURNING id, attempts, mode, input_kind, config, kind, parent_id",
            (worker_id, now + lease_seconds, now, now)).fetchone()
    if row is None:
        return None
    return Claim(row["id"], worker_id, row["attempts"], row["mode"], row["input_kind"],
                 json.loads(row["config"]), row["kind"], row["parent_id"])


def claim_job_by_id(conn: Conn, job_id: str, worker_id: str, lease_seconds: float,
                    now: float | None = None) -> Claim | str:
    """Take job ``job_id`` for a queue task (PostgreSQL + procrastinate).
    Returns the Claim, or why not: "done" (terminal or unknown: nothing to
    do), "busy" (another live task holds an unexpired lease: try later), or
    "exhausted" (a stalled job that used ``max_attempts``: failed now with
    ``worker_lost``)."""
    now = time.time() if now is None else now
    # the common case, a queued job, in one round trip; anything else is looked at below
    (fast,) = write_batch(conn, [(_CLAIM_BY_ID + " AND status = 'queued'" + _CLAIM_RETURNING,
                                  (worker_id, now + lease_seconds, now, now, job_id))], durable=False)
    if fast.rows:
        return _claim_of(fast.rows[0], worker_id)
    with write_tx(conn, durable=False):
        row = conn.execute("SELECT status, attempts, max_attempts, lease_expires_at FROM jobs WHERE id = ?",
                           (job_id,)).fetchone()
        if row is None or row["status"] in TERMINAL:
            return "done"
        if row["status"] == "running":
            if row["lease_expires_at"] is not None and row["lease_expires_at"] >= now:
                return "busy"
            if row["attempts"] >= row["max_attempts"]:
                conn.execute(
                    "UPDATE jobs SET status = 'failed', error_code = 'worker_lost',"
                    " error_message = 'the worker running this job stopped ' || attempts || ' time(s); giving up',"
                    " worker_id = NULL, lease_expires_at = NULL, finished_at = ?, updated_at = ? WHERE id = ?",
                    (now, now, job_id))
                return "exhausted"
        row = conn.execute(_CLAIM_BY_ID + _CLAIM_RETURNING,
                           (worker_id, now + lease_seconds, now, now, job_id)).fetchone()
    return _claim_of(row, worker_id)


_CLAIM_BY_ID = ("UPDATE jobs SET status = 'running', worker_id = ?, attempts = attempts + 1,"
                " lease_expires_at = ?, started_at = COALESCE(started_at, ?), updated_at = ?,"
                " error_code = NULL, error_message = NULL, error_detail = NULL WHERE id = ?")
_CLAIM_RETURNING = " RETURNING id, attempts, mode, input_kind, config, kind, parent_id"


def _claim_of(row: Any, worker_id: str) -> Claim:
    return Claim(row["id"], worker_id, row["attempts"], row["mode"], row["input_kind"],
                 json.loads(row["config"]), row["kind"], row["parent_id"])


OWNED_BY_CLAIM = "id = ? AND worker_id = ? AND attempts = ? AND status = 'running'"


def heartbeat(conn: Conn, claim: Claim, lease_seconds: float, now: float | None = None) -> bool:
    """Extend the lease; False when the job is no longer ours."""
    now = time.time() if now is None else now
    (cur,) = write_batch(conn, [(f"UPDATE jobs SET lease_expires_at = ? WHERE {OWNED_BY_CLAIM}",
                                 (now + lease_seconds, claim.job_id, claim.worker_id, claim.attempt))],
                         durable=False)
    return cur.rowcount == 1


def set_progress(conn: Conn, claim: Claim, stage: str, done: int, total: int,
                 now: float | None = None) -> bool:
    """Record progress on the job row and append a progress row."""
    now = time.time() if now is None else now
    owned = (claim.job_id, claim.worker_id, claim.attempt)
    cur, _ = write_batch(conn, [
        (f"UPDATE jobs SET progress_stage = ?, progress_done = ?, progress_total = ?, updated_at = ?"
         f" WHERE {OWNED_BY_CLAIM}", (stage, done, total, now, *owned)),
        ("INSERT INTO job_progress (job_id, attempt, stage, done, total, at) SELECT ?, ?, ?, ?, ?, ?"
         f" WHERE EXISTS (SELECT 1 FROM jobs WHERE {OWNED_BY_CLAIM})",
         (claim.job_id, claim.attempt, stage, done, total, now, *owned))], durable=False)
    return cur.rowcount == 1


def still_owned(conn: Conn, claim: Claim) -> bool:
    """Whether ``claim`` still owns its job (False once cancelled, failed or
    taken over). A read only: cheap enough to ask several times a second."""
    row = conn.execute(f"SELECT 1 FROM jobs WHERE {OWNED_BY_CLAIM}",
                       (claim.job_id, claim.worker_id, claim.attempt)).fetchone()
    return row is not None


def fail_job(conn: Conn, claim: Claim, code: str, message: str, detail: Any = None,
             now: float | None = None) -> bool:
    now = time.time() if now is None else now
    (cur,) = write_batch(conn, [(
        f"UPDATE jobs SET status = 'failed', error_code = ?, error_message = ?, error_detail = ?,"
        f" lease_expires_at = NULL, finished_at = ?, updated_at = ? WHERE {OWNED_BY_CLAIM}",
        (code, message, json.dumps(detail, default=str), now, now, claim.job_id, claim.worker_id, claim.attempt))])
    return cur.rowcount == 1


def release_job(conn: Conn, claim: Claim, now: float | None = None) -> bool:
    """Give a job back to the queue without counting the attempt (graceful
    shutdown)."""
    now = time.time() if now is None else now
    with write_tx(conn):
        cur = conn.execute(
            f"UPDATE jobs SET status = 'queued', attempts = attempts - 1, worker_id = NULL,"
            f" lease_expires_at = NULL, updated_at = ? WHERE {OWNED_BY_CLAIM}",
            (now, claim.job_id, claim.worker_id, claim.attempt))
    return cur.rowcount == 1


def reconcile_expired(conn: Conn, now: float | None = None) -> tuple[list[str], list[str]]:
    """Put running jobs whose lease expired back to queued, or fail them with
    ``worker_lost`` once they used ``max_attempts``. Returns (requeued, failed)."""
    now = time.time() if now is None else now
    with write_tx(conn):
        failed = [r[0] for r in conn.execute(
            "UPDATE jobs SET status = 'failed', error_code = 'worker_lost',"
            " error_message = 'the worker running this job stopped ' || attempts || ' time(s); giving up',"
            " worker_id = NULL, lease_expires_at = NULL, finished_at = ?, updated_at = ?"
            " WHERE status = 'running' AND lease_expires_at < ? AND attempts >= max_attempts RETURNING id",
            (now, now, now)).fetchall()]
        requeued = [r[0] for r in conn.execute(
            "UPDATE jobs SET status = 'queued', worker_id = NULL, lease_expires_at = NULL, updated_at = ?"
            " WHERE status = 'running' AND lease_expires_at < ? RETURNING id", (now, now)).fetchall()]
    return requeued, failed


def cancel_job(conn: Conn, job_id: str, now: float | None = None) -> bool:
    """Cancel a queued or running job (a running worker notices at its next
    heartbeat and discards its work). False if already terminal / unknown."""
    now = time.time() if now is None else now
    with write_tx(conn):
        cur = conn.execute(
            "UPDATE jobs SET status = 'cancelled', worker_id = NULL, lease_expires_at = NULL,"
            " finished_at = ?, updated_at = ? WHERE id = ? AND status IN ('queued', 'running')",
            (now, now, job_id))
    return cur.rowcount == 1


def _job(conn: Conn, row: Any) -> JobRecord:
    serials = [r[0] for r in conn.execute(
        "SELECT serial FROM job_cameras WHERE job_id = ? ORDER BY camera", (row["id"],))]
    detail = row["error_detail"]
    return JobRecord(
        id=row["id"], status=row["status"], mode=row["mode"], input_kind=row["input_kind"],
        config=json.loads(row["config"]), station=row["station"], attempts=row["attempts"],
        max_attempts=row["max_attempts"], worker_id=row["worker_id"],
        lease_expires_at=row["lease_expires_at"], progress_stage=row["progress_stage"],
        progress_done=row["progress_done"], progress_total=row["progress_total"],
        error_code=row["error_code"], error_message=row["error_message"],
        error_detail=None if detail is None else json.loads(detail),
        created_at=row["created_at"], updated_at=row["updated_at"], started_at=row["started_at"],
        finished_at=row["finished_at"], camera_serials=serials,
        kind=row["kind"] if "kind" in row.keys() else "calibration",
        parent_id=row["parent_id"] if "parent_id" in row.keys() else None)
