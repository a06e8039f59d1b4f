"""Store rows -> API JSON (times as ISO 8601 UTC, links)."""
from __future__ import annotations

import datetime as dt
from typing import Any

from store.db import Conn
from store.figures import document_verdict
from store.jobs import JobRecord, job_inputs
from store.results import get_result

API = "/api/v1/calibrations"


def iso(t: float | None) -> str | None:
    if t is None:
        return None
    return dt.datetime.fromtimestamp(t, dt.UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def links(job: JobRecord, cameras: list[int] | None = None) -> dict[str, Any]:
    """The job's links. ``report`` needs an API key (a browser has none):
    ``report_link`` answers a signed, expiring URL that opens in a browser."""
    out: dict[str, Any] = {
        "self": f"{API}/{job.id}", "events": f"{API}/{job.id}/events", "report": f"/reports/{job.id}",
        "report_link": f"{API}/{job.id}/report-link",
        "models": [f"{API}/{job.id}/model/{i}" for i in (cameras or [])]}
    if job.mode == "stereo" and cameras and {0, 1} <= set(cameras):
        out["stereo"] = f"{API}/{job.id}/stereo"
    return out


def job_verdict(document: dict[str, Any] | None) -> str | None:
    """"pass" / "fail" of a result document (store.figures.document_verdict)."""
    return document_verdict(document)


def error_of(job: JobRecord) -> dict[str, Any] | None:
    if job.error_code is None:
        return None
    return {"code": job.error_code, "message": job.error_message or "", "detail": job.error_detail}


def progress_of(job: JobRecord) -> dict[str, Any]:
    return {"stage": job.progress_stage, "done": job.progress_done, "total": job.progress_total}


def job_view(conn: Conn, job: JobRecord) -> dict[str, Any]:
    """The full GET /api/v1/calibrations/{id} body."""
    result = get_result(conn, job.id) if job.status == "succeeded" else None
    counts: dict[int, int] = {}
    for inp in job_inputs(conn, job.id):
        if inp.kind == "image":
            counts[inp.camera] = counts.get(inp.camera, 0) + 1
    return {
        "id": job.id, "status": job.status, "mode": job.mode, "input": job.input_kind,
        "kind": job.kind, "parent_id": job.parent_id,
        "station": job.station, "camera_serials": job.camera_serials,
        "attempts": job.attempts, "max_attempts": job.max_attempts, "progress": progress_of(job),
        "created_at": iso(job.created_at), "updated_at": iso(job.updated_at),
        "started_at": iso(job.started_at), "finished_at": iso(job.finished_at),
        "images": [counts[c] for c in sorted(counts)], "config": job.config,
        "error": error_of(job), "result": result.document if result else None,
        "links": links(job, sorted(result.models) if result else None),
    }


def job_summary(job: JobRecord, cameras: list[int] | None = None, document: dict[str, Any] | None = None,
                verdict: str | None = None) -> dict[str, Any]:
    """A list item: ``cameras`` with model files and the result ``document``
    of a succeeded job (or its ``verdict`` from the figures table) give its
    model links and verdict."""
    return {"id": job.id, "status": job.status, "mode": job.mode, "kind": job.kind, "station": job.station,
            "camera_serials": job.camera_serials, "attempts": job.attempts,
            "created_at": iso(job.created_at), "updated_at": iso(job.updated_at),
            "finished_at": iso(job.finished_at),
            "verdict": job_verdict(document) if document is not None else verdict,
            "error": error_of(job), "links": links(job, cameras)}


def job_snapshot(job: JobRecord) -> dict[str, Any]:
    """What the events stream sends on each change."""
    return {"id": job.id, "status": job.status, "attempts": job.attempts, "progress": progress_of(job),
            "error": error_of(job), "updated_at": iso(job.updated_at)}
