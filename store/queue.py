"""The external job queue on PostgreSQL: procrastinate's jobs live in the
same database (its own ``procrastinate_*`` tables), so a job row and its
queue entry are written in ONE transaction here, with procrastinate's own
SQL function. On SQLite there is no external queue (local workers claim
``jobs`` rows directly) and these functions do nothing.

One procrastinate task per job kind (:data:`TASKS`); every task takes
``{"job_id": ...}``. The job row stays the truth the API reads.
"""
from __future__ import annotations

import json

from store.db import Conn, dialect

QUEUE = "calsvc"
# what a job computes -> its procrastinate task name
TASKS = {
    "calibration": "calsvc.calibration",
    "rerun": "calsvc.rerun",
    "stereo_error_model": "calsvc.stereo_error_model",
    "selfcal": "calsvc.selfcal",
}


def uses_external_queue(conn: Conn) -> bool:
    """True on PostgreSQL: jobs are deferred to procrastinate."""
    return dialect(conn) == "postgresql"


def task_name(kind: str, parent_id: str | None) -> str:
    """The task of a job: a calibration with a parent is a re-run."""
    if kind == "calibration" and parent_id is not None:
        return TASKS["rerun"]
    return TASKS[kind]


def defer(conn: Conn, job_id: str, kind: str, parent_id: str | None) -> int | None:
    """Inside the caller's write transaction: put job ``job_id`` on
    procrastinate's queue (PostgreSQL only); returns procrastinate's job id."""
    if not uses_external_queue(conn):
        return None
    row = conn.execute(
        "SELECT procrastinate_defer_jobs_v1(ARRAY[ROW(?, ?, 0, NULL, NULL, CAST(? AS jsonb), NULL)"
        "::procrastinate_job_to_defer_v1])",
        (QUEUE, task_name(kind, parent_id), json.dumps({"job_id": job_id}))).fetchone()
    return int(row[0][0])


def queue_entries(conn: Conn, job_id: str) -> list[tuple[int, str, int]]:
    """procrastinate's jobs for ``job_id``: (id, status, attempts), oldest first."""
    if not uses_external_queue(conn):
        return []
    return [(int(r[0]), str(r[1]), int(r[2])) for r in conn.execute(
        "SELECT id, status, attempts FROM procrastinate_jobs WHERE args ->> 'job_id' = ? ORDER BY id", (job_id,))]
