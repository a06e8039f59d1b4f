"""A job's result set (document, model files, corners, report) and extra
report sections. One result set per job, enforced by ``results.job_id``
being the primary key; :func:`complete_job` replaces it, never duplicates."""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from typing import Any

from store.db import Conn, write_tx
from store.figures import write_figures
from store.jobs import OWNED_BY_CLAIM, Claim


@dataclass
class ResultSet:
    """What a finished job stores; blob digests must already be on disk.

    blob_sizes: sha256 -> size in bytes, for every digest referenced here.
    models: camera index -> sha256 of its .cameramodel text.
    """

    document: dict[str, Any]
    models: dict[int, str]
    blob_sizes: dict[str, int]
    report_sha256: str | None = None
    report_error: str | None = None
    corners_sha256: str | None = None
    report_inputs_sha256: str | None = None  # the figures the report is rendered from on its first request
    sections: list[tuple[str, str]] = field(default_factory=list)  # (name, html)


@dataclass(frozen=True)
class StoredResult:
    job_id: str
    attempt: int
    document: dict[str, Any]
    report_sha256: str | None
    report_error: str | None
    corners_sha256: str | None
    models: dict[int, str]
    created_at: float
    report_inputs_sha256: str | None = None


def mark_succeeded(conn: Conn, claim: Claim, result: ResultSet, now: float) -> bool:
    """Inside the caller's write transaction: mark the job succeeded if
    ``claim`` still owns it and register the result's blobs. False (nothing
    written) if the job is no longer ours."""
    cur = conn.execute(
        f"UPDATE jobs SET status = 'succeeded', lease_expires_at = NULL, finished_at = ?, updated_at = ?,"
        f" error_code = NULL, error_message = NULL, error_detail = NULL WHERE {OWNED_BY_CLAIM}",
        (now, now, claim.job_id, claim.worker_id, claim.attempt))
    if cur.rowcount != 1:
        return False
    for sha, size in result.blob_sizes.items():
        conn.execute("INSERT INTO blobs (sha256, size_bytes, created_at) VALUES (?, ?, ?)"
                     " ON CONFLICT (sha256) DO NOTHING", (sha, size, now))
    return True


def replace_result_set(conn: Conn, claim: Claim, result: ResultSet, now: float) -> None:
    """Inside the caller's write transaction: the job's one result set
    (document, models, report sections), replacing any earlier one."""
    conn.execute("DELETE FROM results WHERE job_id = ?", (claim.job_id,))  # cascades to result_models
    conn.execute(
        "INSERT INTO results (job_id, attempt, document, report_sha256, report_error, corners_sha256,"
        " report_inputs_sha256, created_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
        (claim.job_id, claim.attempt, json.dumps(result.document), result.report_sha256,
         result.report_error, result.corners_sha256, result.report_inputs_sha256, now))
    for cam, sha in sorted(result.models.items()):
        conn.execute("INSERT INTO result_models (job_id, camera, sha256) VALUES (?, ?, ?)", (claim.job_id, cam, sha))
    for pos, (name, html) in enumerate(result.sections):
        put_section(conn, claim.job_id, name, html, pos, now)
    write_figures(conn, claim.job_id, result.document)


def complete_job(conn: Conn, claim: Claim, result: ResultSet, now: float | None = None) -> bool:
    """In ONE transaction: mark the job succeeded (only if ``claim`` still
    owns it) and replace its result set. Returns False, writing nothing, if
    the job is no longer ours (lease lost, cancelled)."""
    now = time.time() if now is None else now
    with write_tx(conn):
        if not mark_succeeded(conn, claim, result, now):
            return False
        replace_result_set(conn, claim, result, now)
    return True


def get_result(conn: Conn, job_id: str) -> StoredResult | None:
    row = conn.execute("SELECT * FROM results WHERE job_id = ?", (job_id,)).fetchone()
    if row is None:
        return None
    models = {r["camera"]: r["sha256"] for r in conn.execute(
        "SELECT camera, sha256 FROM result_models WHERE job_id = ? ORDER BY camera", (job_id,))}
    return StoredResult(job_id=row["job_id"], attempt=row["attempt"], document=json.loads(row["document"]),
                        report_sha256=row["report_sha256"], report_error=row["report_error"],
                        corners_sha256=row["corners_sha256"], models=models, created_at=row["created_at"],
                        report_inputs_sha256=row["report_inputs_sha256"])


def cache_report(conn: Conn, job_id: str, attempt: int, *, sha256: str | None, size_bytes: int = 0,
                 error: str | None = None, now: float | None = None) -> bool:
    """Record the report rendered on its first request (its blob already on
    disk), or why it could not be rendered, on the result of ``attempt``.
    False when that result was replaced meanwhile (a newer attempt)."""
    now = time.time() if now is None else now
    with write_tx(conn):
        if sha256 is not None:
            conn.execute("INSERT INTO blobs (sha256, size_bytes, created_at) VALUES (?, ?, ?)"
                         " ON CONFLICT (sha256) DO NOTHING", (sha256, size_bytes, now))
        cur = conn.execute("UPDATE results SET report_sha256 = ?, report_error = ? WHERE job_id = ? AND attempt = ?",
                           (sha256, error, job_id, attempt))
    return cur.rowcount == 1


def count_results(conn: Conn, job_id: str) -> int:
    return conn.execute("SELECT COUNT(*) FROM results WHERE job_id = ?", (job_id,)).fetchone()[0]


def put_report_section(conn: Conn, job_id: str, name: str, html: str,
                       position: int = 100, now: float | None = None) -> None:
    """Add (or replace, by name) an HTML section appended to the job's report."""
    now = time.time() if now is None else now
    with write_tx(conn):
        put_section(conn, job_id, name, html, position, now)


def report_sections(conn: Conn, job_id: str) -> list[tuple[str, str]]:
    """(name, html) in position order."""
    return [(r[0], r[1]) for r in conn.execute(
        "SELECT name, html FROM report_sections WHERE job_id = ? ORDER BY position, id", (job_id,))]


def referenced_blobs(conn: Conn) -> set[str]:
    """Every digest a row points at (blob files outside this set are orphans)."""
    rows = conn.execute(
        "SELECT sha256 FROM job_inputs UNION SELECT sha256 FROM result_models"
        " UNION SELECT report_sha256 FROM results WHERE report_sha256 IS NOT NULL"
        " UNION SELECT corners_sha256 FROM results WHERE corners_sha256 IS NOT NULL"
        " UNION SELECT report_inputs_sha256 FROM results WHERE report_inputs_sha256 IS NOT NULL"
        " UNION SELECT sha256 FROM capture_frames").fetchall()
    return {r[0] for r in rows}


def put_section(conn: Conn, job_id: str, name: str, html: str, position: int, now: float) -> None:
    conn.execute(
        "INSERT INTO report_sections (job_id, name, position, html, created_at) VALUES (?, ?, ?, ?, ?)"
        " ON CONFLICT (job_id, name) DO UPDATE SET html = excluded.html, position = excluded.position,"
        " created_at = excluded.created_at", (job_id, name, position, html, now))
