"""Batch jobs: many re-runs of stored calibrations chosen by a filter (no
re-upload: the re-run path of service.followup_submit), or one calibration
job per folder of an uploaded archive (service.batch_archive); progress and
the verdicts before / after, from the jobs and the figures table."""
from __future__ import annotations

from typing import Any

from pydantic import BaseModel, Field

from service.auth import Principal
from service.errors import ApiError, not_found
from service.followup_submit import submit_rerun
from service.job_config import apply_profile, merge_config, validated_config
from service.presenters import API, iso
from store.batches import Batch, add_batch_jobs, batch_counts, batch_jobs, batch_size, create_batch, get_batch, rerun_candidates
from store.db import Conn
from store.figures import job_figures
from store.jobs import get_job

BATCHES = "/api/v1/batches"
MAX_BATCH_JOBS = 5000
STATES = ("queued", "running", "succeeded", "failed", "cancelled")


class BatchFilter(BaseModel):
    """Which stored calibrations to re-run (every field optional; AND)."""

    model_config = {"extra": "forbid"}
    station: str | None = Field(None, max_length=200)
    since: str | None = Field(None, max_length=64, description="ISO 8601 or Unix seconds (calibration time)")
    until: str | None = Field(None, max_length=64)
    serials: list[str] | None = Field(None, max_length=MAX_BATCH_JOBS)


class BatchRequest(BaseModel):
    model_config = {"extra": "forbid"}
    filter: BatchFilter = Field(default_factory=BatchFilter)
    config: dict[str, Any] = Field(default_factory=dict, description="config keys to change, merged over each "
                                   "calibration's config (as POST .../rerun)")
    profile: str | None = Field(None, max_length=200, description="re-evaluate with this acceptance profile "
                                "(merged into the config as its `profile`)")


def start_rerun_batch(conn: Conn, principal: Principal, body: BatchRequest, *,
                      max_attempts: int, since: float | None, until: float | None) -> tuple[str, int]:
    """Create the batch and one re-run per matching calibration. Everything
    that can be refused is checked before anything is written: no match
    (422 ``empty_batch``), too many (413 ``batch_too_large``), a config the
    re-run refuses (its 422, checked on the first calibration)."""
    only = principal.station_filter
    f = body.filter
    if only is not None and f.station is not None and f.station != only:
        raise ApiError(422, "empty_batch", "no calibration matches the filter", {"filter": f.model_dump()})
    ids = rerun_candidates(conn, station=only or f.station, since=since, until=until, serials=f.serials,
                           limit=MAX_BATCH_JOBS)
    if not ids:
        raise ApiError(422, "empty_batch", "no calibration matches the filter", {"filter": f.model_dump()})
    if len(ids) > MAX_BATCH_JOBS:
        raise ApiError(413, "batch_too_large", f"the filter matches more than {MAX_BATCH_JOBS} calibrations; "
                       "narrow it (station, since/until, serials)", {"limit": MAX_BATCH_JOBS})
    change = dict(body.config)
    if body.profile is not None:
        change = merge_config(change, {"profile": body.profile})
    parents = []
    for jid in ids:
        job = get_job(conn, jid)
        if job is not None and principal.can_see(job):
            parents.append(job)
    first = parents[0]

    # the re-run's own check (profile resolution included), before anything is written
    validated_config(apply_profile(conn, first.config, change))
    batch_id = create_batch(conn, "rerun", None if principal.all_stations else principal.station,
                            {"filter": f.model_dump(), "config": change})
    rows = []
    for parent in parents:
        rows.append((submit_rerun(conn, parent, change, max_attempts=max_attempts), parent.id, ""))
        if len(rows) == 200:
            add_batch_jobs(conn, batch_id, rows, start=_count(conn, batch_id))
            rows = []
    if rows:
        add_batch_jobs(conn, batch_id, rows, start=_count(conn, batch_id))
    return batch_id, len(parents)


def _count(conn: Conn, batch_id: str) -> int:
    return batch_size(conn, batch_id)


def visible_batch(conn: Conn, batch_id: str, principal: Principal) -> Batch:
    b = get_batch(conn, batch_id)
    if b is None or not (principal.all_stations or (b.station is not None and b.station == principal.station)):
        raise not_found("batch", batch_id)
    return b


def progress_of(counts: dict[str, int]) -> dict[str, Any]:
    total = sum(counts.values())
    out: dict[str, Any] = {s: counts.get(s, 0) for s in STATES}
    out["total"] = total
    out["finished"] = sum(counts.get(s, 0) for s in ("succeeded", "failed", "cancelled"))
    out["done"] = total > 0 and out["finished"] == total
    return out


def batch_summary_item(b: Batch, counts: dict[str, int]) -> dict[str, Any]:
    return {"id": b.id, "kind": b.kind, "station": b.station, "created_at": iso(b.created_at),
            "request": b.request, "progress": progress_of(counts), "links": {"self": f"{BATCHES}/{b.id}"}}


def batch_view(conn: Conn, b: Batch) -> dict[str, Any]:
    """The GET /api/v1/batches/{id} body: progress, the jobs, and the
    summary table (verdicts before -> after for re-runs)."""
    jobs = batch_jobs(conn, b.id)
    ids = [j.job_id for j in jobs] + [j.source_id for j in jobs if j.source_id]
    figs = job_figures(conn, ids)
    counts: dict[str, int] = {}
    items = []
    changes: dict[str, int] = {}
    for j in jobs:
        counts[j.status] = counts.get(j.status, 0) + 1
        after = figs.get(j.job_id)
        before = figs.get(j.source_id) if j.source_id else None
        v_after = after[0].job_verdict if after else None
        v_before = before[0].job_verdict if before else None
        item: dict[str, Any] = {"id": j.job_id, "status": j.status, "label": j.label, "source_id": j.source_id,
                                "verdict_before": v_before, "verdict": v_after,
                                "serials": [r.serial for r in after or before or [] if r.serial],
                                "links": {"self": f"{API}/{j.job_id}"}}
        if after and before:
            item["fx_change_px"] = (after[0].fx - before[0].fx) if after[0].fx is not None and before[0].fx is not None \
                else None
        items.append(item)
        if b.kind == "rerun" and j.status == "succeeded":
            key = f"{v_before or 'none'}->{v_after or 'none'}"
            changes[key] = changes.get(key, 0) + 1
    return {**batch_summary_item(b, counts), "jobs": items,
            "summary": {"verdicts": changes, "changed": sum(n for k, n in changes.items()
                                                            if k.split("->")[0] != k.split("->")[1])}}


def counts_for(conn: Conn, batches: list[Batch]) -> dict[str, dict[str, int]]:
    return batch_counts(conn, [b.id for b in batches])
