"""Follow-up jobs: jobs that start from a stored calibration (migration 0003): re-runs with a
changed config (kind 'calibration' with a parent), stereo error models
(kind 'stereo_error_model') and stereo self-calibrations (kind 'selfcal'),
their options, the stored error-model documents and the calibration
versions of a rig.

A follow-up job and its inputs are created in ONE transaction with its kind
set, so a worker can never claim it as a plain calibration. Its completion
(result set, error-model row, version row, sections added to the parent's
report) is one transaction too, conditional on the claim still owning it.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from typing import Any

from store.db import Conn, write_tx
from store.jobs import Claim, NewInput, insert_inputs, new_job_id
from store.queue import defer
from store.results import ResultSet, mark_succeeded, put_section, replace_result_set

KINDS = ("calibration", "stereo_error_model", "selfcal")


@dataclass
class NewFollowupJob:
    """kind: one of KINDS; parent_id: the job it starts from.
    config: the effective CalibrationConfig JSON of the new job (re-runs: the
    merged config; other kinds: the parent's). inputs: files of the job
    (re-runs: the parent's blobs again; pairs: uploaded scene images with
    camera 0 = left, 1 = right). options: JSON-able kind-specific options.
    correspondences: selfcal table (N, 4) px as nested lists, or None."""

    kind: str
    parent_id: str
    mode: str
    input_kind: str
    config: dict[str, Any]
    inputs: list[NewInput]
    options: dict[str, Any] = field(default_factory=dict)
    correspondences: list[list[float]] | None = None
    input_source: str = "parent"
    station: str | None = None
    camera_serials: list[str] = field(default_factory=list)
    max_attempts: int = 3


@dataclass(frozen=True)
class FollowupInfo:
    job_id: str
    kind: str
    parent_id: str
    options: dict[str, Any]
    correspondences: list[list[float]] | None
    input_source: str


def create_followup_job(conn: Conn, job: NewFollowupJob, now: float | None = None) -> str:
    """Insert the job row (with kind and parent), its inputs and options in
    ONE transaction; returns the new job id. Blob files must exist."""
    if job.kind not in KINDS:
        raise ValueError(f"unknown job kind {job.kind!r}")
    now = time.time() if now is None else now
    job_id = new_job_id()
    with write_tx(conn):
        conn.execute(
            "INSERT INTO jobs (id, status, mode, input_kind, config, station, max_attempts, created_at,"
            " updated_at, kind, parent_id) VALUES (?, 'queued', ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (job_id, job.mode, job.input_kind, json.dumps(job.config), job.station, job.max_attempts,
             now, now, job.kind, job.parent_id))
        insert_inputs(conn, job_id, job.inputs, job.camera_serials, now)
        conn.execute(
            "INSERT INTO derived_jobs (job_id, parent_id, options, correspondences, input_source)"
            " VALUES (?, ?, ?, ?, ?)",
            (job_id, job.parent_id, json.dumps(job.options),
             None if job.correspondences is None else json.dumps(job.correspondences), job.input_source))
        defer(conn, job_id, job.kind, job.parent_id)
    return job_id


def job_kind(conn: Conn, job_id: str) -> tuple[str, str | None] | None:
    """(kind, parent_id) of a job, or None if unknown."""
    row = conn.execute("SELECT kind, parent_id FROM jobs WHERE id = ?", (job_id,)).fetchone()
    return None if row is None else (row["kind"], row["parent_id"])


def followup_info(conn: Conn, job_id: str) -> FollowupInfo | None:
    row = conn.execute("SELECT j.kind, d.* FROM derived_jobs d JOIN jobs j ON j.id = d.job_id"
                       " WHERE d.job_id = ?", (job_id,)).fetchone()
    if row is None:
        return None
    corr = row["correspondences"]
    return FollowupInfo(job_id=row["job_id"], kind=row["kind"], parent_id=row["parent_id"],
                       options=json.loads(row["options"]), correspondences=None if corr is None else json.loads(corr),
                       input_source=row["input_source"])


def children(conn: Conn, job_id: str) -> list[dict[str, Any]]:
    """Follow-up jobs of ``job_id``, oldest first: {id, kind, status, created_at}."""
    rows = conn.execute("SELECT id, kind, status, created_at FROM jobs WHERE parent_id = ?"
                        " ORDER BY created_at, id", (job_id,)).fetchall()
    return [dict(r) for r in rows]


@dataclass
class FollowupCompletion:
    """What a follow-up job stores on success besides its result set.

    error_model: (calibration id, document) for a stereo_error_model job.
    new_version_of / version_reason: for a selfcal job: the calibration
        (version) whose next version the job's result models are, and why;
        the version number is assigned in the completing transaction and
        written into the result document as "calibration_version".
    parent_sections: (name, html, position) report sections added to (or
        replacing by name in) the PARENT's report.
    """

    error_model: tuple[str, dict[str, Any]] | None = None
    new_version_of: str | None = None
    version_reason: str = "selfcal"
    parent_sections: list[tuple[str, str, int]] = field(default_factory=list)


def complete_followup_job(conn: Conn, claim: Claim, result: ResultSet, extra: FollowupCompletion,
                         now: float | None = None) -> bool:
    """As store.results.complete_job, plus ``extra``, in ONE transaction.
    False (nothing written) if ``claim`` no longer owns the job."""
    now = time.time() if now is None else now
    with write_tx(conn):
        if not mark_succeeded(conn, claim, result, now):
            return False
        version_row = None
        if extra.new_version_of is not None:
            root, version = _root_and_version(conn, extra.new_version_of)
            nxt = 1 + max(version, conn.execute("SELECT COALESCE(MAX(version), 1) FROM calibration_versions"
                                                " WHERE root_id = ?", (root,)).fetchone()[0])
            version_row = (claim.job_id, root, extra.new_version_of, nxt, extra.version_reason, now)
            result.document["calibration_version"] = {"root_id": root, "version": nxt,
                                                      "parent_id": extra.new_version_of}
        replace_result_set(conn, claim, result, now)
        if extra.error_model is not None:
            cal_id, doc = extra.error_model
            conn.execute("INSERT INTO stereo_error_models (job_id, calibration_id, document, created_at)"
                         " VALUES (?, ?, ?, ?) ON CONFLICT (job_id) DO UPDATE SET document = excluded.document,"
                         " created_at = excluded.created_at", (claim.job_id, cal_id, json.dumps(doc), now))
        if version_row is not None:
            conn.execute("DELETE FROM calibration_versions WHERE job_id = ?", (claim.job_id,))
            conn.execute("INSERT INTO calibration_versions (job_id, root_id, parent_id, version, reason, created_at)"
                         " VALUES (?, ?, ?, ?, ?, ?)", version_row)
        if extra.parent_sections:
            parent = conn.execute("SELECT parent_id FROM jobs WHERE id = ?", (claim.job_id,)).fetchone()[0]
            for name, html, position in extra.parent_sections:
                put_section(conn, parent, name, html, position, now)
    return True


def _root_and_version(conn: Conn, job_id: str) -> tuple[str, int]:
    row = conn.execute("SELECT root_id, version FROM calibration_versions WHERE job_id = ?", (job_id,)).fetchone()
    return (job_id, 1) if row is None else (row["root_id"], row["version"])


def version_info(conn: Conn, job_id: str) -> dict[str, Any]:
    """{"root_id", "version", "parent_id", "reason", "versions": [{job_id,
    version, reason, created_at}]} of the rig lineage ``job_id`` belongs to
    (a plain calibration is version 1 of its own lineage)."""
    root, version = _root_and_version(conn, job_id)
    row = conn.execute("SELECT parent_id, reason FROM calibration_versions WHERE job_id = ?", (job_id,)).fetchone()
    rows = conn.execute("SELECT job_id, version, reason, created_at FROM calibration_versions WHERE root_id = ?"
                        " ORDER BY version", (root,)).fetchall()
    return {"root_id": root, "version": version, "parent_id": row["parent_id"] if row else None,
            "reason": row["reason"] if row else "calibration",
            "versions": [{"job_id": root, "version": 1, "reason": "calibration"}] + [dict(r) for r in rows]}


def latest_error_model(conn: Conn, calibration_id: str) -> tuple[str, dict[str, Any], float] | None:
    """(job id, document, created_at) of the newest stereo error model of a
    calibration, or None."""
    row = conn.execute("SELECT job_id, document, created_at FROM stereo_error_models WHERE calibration_id = ?"
                       " ORDER BY created_at DESC, job_id DESC LIMIT 1", (calibration_id,)).fetchone()
    return None if row is None else (row["job_id"], json.loads(row["document"]), row["created_at"])
