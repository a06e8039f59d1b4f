"""/api/v1/calibrations: submit (multipart), read, list, follow (SSE), cancel."""
from __future__ import annotations

import datetime as dt
import json
import logging
import time
from collections.abc import AsyncIterator
from typing import Annotated, Literal

import anyio
from fastapi import APIRouter, Header, Query, Request
from fastapi.responses import JSONResponse, Response, StreamingResponse
from starlette.background import BackgroundTask
from starlette.concurrency import run_in_threadpool

from service.auth import ReadKey, SubmitKey, check_station_claim, list_station, visible_job
from service.deps import BlobsDep, ConnDep, SettingsDep
from service.errors import ApiError, ErrorResponse, not_found
from service.presenters import API, job_snapshot, job_summary, job_view
from service.schemas import Accepted, JobPage, JobResource
from service.schemas import Status as StatusValue
from service.strict_query import STRICT_QUERY
from service.submit import FILE_FIELDS, TEXT_FIELDS, submit
from service.upload import receive_multipart
from store import connect
from store.figures import job_figures
from store.jobs import JobRecord, cancel_job, get_job, list_jobs, result_model_cameras

log = logging.getLogger(__name__)

router = APIRouter(prefix=API, tags=["calibrations"], dependencies=[STRICT_QUERY])

_ERRORS = {s: {"model": ErrorResponse} for s in (401, 403, 404, 409, 413, 415, 422)}

_UPLOAD_BODY = {
    "requestBody": {
        "required": True,
        "content": {"multipart/form-data": {"schema": {
            "type": "object",
            "required": ["config"],
            "properties": {
                "config": {"type": "string", "description": "CalibrationConfig JSON, e.g. "
                           '{"board": "chessboard:9x6:0.025", "lensmodel": "LENSMODEL_OPENCV8"}'},
                "images": {"type": "array", "items": {"type": "string", "format": "binary"},
                           "description": "mono: the camera's images"},
                "cam0": {"type": "array", "items": {"type": "string", "format": "binary"},
                         "description": "stereo: camera 0 images (paired with cam1 by file name or order)"},
                "cam1": {"type": "array", "items": {"type": "string", "format": "binary"}},
                "corners": {"type": "string", "format": "binary",
                            "description": "instead of images: one corners.vnl file (needs config.imagersize)"},
            },
        }}},
    }
}


@router.post("", status_code=202, response_model=Accepted, openapi_extra=_UPLOAD_BODY,
             responses=_ERRORS, summary="Submit a calibration job")
async def create_calibration(
    request: Request, settings: SettingsDep, blobs: BlobsDep, principal: SubmitKey,
    idempotency_key: Annotated[str | None, Header(max_length=200)] = None,
) -> JSONResponse:
    """Receive the upload (streamed to disk), check it, queue the job. No
    calibration happens here: the answer is 202 with the job id at once."""
    t0 = time.perf_counter()
    upload = await receive_multipart(
        request, settings.upload_tmp_dir, max_bytes=settings.max_upload_bytes, max_files=settings.max_files,
        max_field_bytes=settings.max_config_bytes, file_fields=FILE_FIELDS, text_fields=TEXT_FIELDS,
        max_file_bytes=settings.max_file_bytes, min_free_bytes=settings.min_free_bytes)
    try:
        check_station_claim(principal, upload.fields.get("config"))

        def _submit():  # blocking: decoding, fsync, SQL
            conn = connect(settings.db_url)
            try:
                return submit(conn, blobs, upload, max_attempts=settings.max_attempts,
                              idempotency_key=idempotency_key, idempotency_scope=principal.idempotency_scope,
                              station=principal.submit_station, default_profile=principal.profile)
            finally:
                conn.close()

        t1 = time.perf_counter()
        done = await run_in_threadpool(_submit)
        log.info("upload %s: %.1f MB received in %.2f s, checked and stored in %.2f s", done.job_id,
                 upload.body_bytes / 1e6, t1 - t0, time.perf_counter() - t1)
        if done.created:
            # the state it was created in: a worker may have claimed it already
            status, job_status = 202, "queued"
        else:  # an Idempotency-Key replay: the job as it is now
            conn = connect(settings.db_url)
            try:
                job = get_job(conn, done.job_id)
            finally:
                conn.close()
            assert job is not None
            status, job_status = 200, job.status
    except BaseException:
        upload.cleanup()
        raise
    # the temp dir (what is left in it: duplicates of stored blobs) is removed
    # after the answer is sent: deleting 100 MB takes ~0.1 s here
    return JSONResponse({"id": done.job_id, "status": job_status}, status_code=status,
                        headers={"Location": f"{API}/{done.job_id}"}, background=BackgroundTask(upload.cleanup))


def time_param(name: str, value: str | None) -> float | None:
    """ISO 8601 (a bare date or a time without zone is UTC) or Unix seconds -> Unix seconds."""
    if value is None:
        return None
    try:
        return float(value)
    except ValueError:
        pass
    try:
        t = dt.datetime.fromisoformat(value.replace("Z", "+00:00") if value.endswith("Z") else value)
    except ValueError:
        raise ApiError(422, "invalid_request", f"{name}: {value!r} is neither ISO 8601 nor Unix seconds",
                       {"parameter": name, "value": value}) from None
    if t.tzinfo is None:
        t = t.replace(tzinfo=dt.UTC)
    return t.timestamp()


_TIME_DOC = "created at or after (since) / before (until): ISO 8601 (UTC unless a zone is given) or Unix seconds"


@router.get("", response_model=JobPage, responses=_ERRORS, summary="List calibration jobs, newest first")
def list_calibrations(
    conn: ConnDep, principal: ReadKey,
    status: Annotated[list[StatusValue] | None, Query(description="only jobs in this state (repeatable)")] = None,
    verdict: Annotated[Literal["pass", "fail"] | None,
                       Query(description="only succeeded jobs whose quality gates gave this verdict")] = None,
    station: Annotated[str | None, Query(max_length=200)] = None,
    serial: Annotated[str | None, Query(max_length=200, description="a camera serial of the job")] = None,
    camera_serial: Annotated[str | None, Query(max_length=200, description="the same as serial")] = None,
    since: Annotated[str | None, Query(max_length=64, description=_TIME_DOC)] = None,
    until: Annotated[str | None, Query(max_length=64, description=_TIME_DOC)] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    cursor: Annotated[str | None, Query(max_length=500)] = None,
) -> dict:
    """Filters combine (AND); an unknown query parameter is a 422, never ignored."""
    if serial is not None and camera_serial is not None and serial != camera_serial:
        raise ApiError(422, "invalid_request", "serial and camera_serial name the same filter; give one",
                       {"serial": serial, "camera_serial": camera_serial})
    t_since, t_until = time_param("since", since), time_param("until", until)
    station, nothing = list_station(principal, station)
    if nothing:
        return {"items": [], "next_cursor": None}
    try:
        jobs, nxt = list_jobs(conn, station=station, camera_serial=serial or camera_serial, limit=limit,
                              cursor=cursor, statuses=list(status) if status else None, since=t_since,
                              until=t_until, verdict=verdict)
    except ValueError as e:
        raise ApiError(422, "invalid_cursor", str(e)) from None
    done = [j.id for j in jobs if j.status == "succeeded"]
    cams, figs = result_model_cameras(conn, done), job_figures(conn, done)  # figures: no result JSON parsed
    return {"items": [job_summary(j, cams.get(j.id), verdict=figs[j.id][0].job_verdict if j.id in figs else None)
                      for j in jobs], "next_cursor": nxt}


@router.get("/{job_id}", response_model=JobResource, responses=_ERRORS, summary="A job: status, progress, result")
def get_calibration(job_id: str, conn: ConnDep, principal: ReadKey) -> dict:
    job = visible_job(conn, job_id, principal)
    return job_view(conn, job)


@router.post("/{job_id}/cancel", response_model=JobResource, responses=_ERRORS, summary="Cancel a queued or running job")
def cancel_calibration(job_id: str, conn: ConnDep, principal: SubmitKey) -> dict:
    job = visible_job(conn, job_id, principal)
    if not cancel_job(conn, job_id):
        raise ApiError(409, "already_finished", f"calibration {job_id!r} is already {job.status}")
    job = get_job(conn, job_id)
    assert job is not None
    return job_view(conn, job)


def event_id(job: JobRecord) -> int:
    """The SSE id of a job snapshot: its updated_at in microseconds. Every
    state or progress change moves updated_at, so ids grow with the job's
    history and mean the same on every connection (a reconnect resumes)."""
    return int(round(job.updated_at * 1e6))


def _last_event_id(value: str | None) -> int | None:
    try:
        return int(value) if value is not None else None
    except ValueError:
        return None


@router.get("/{job_id}/events", responses={200: {"content": {"text/event-stream": {}}},
                                            204: {"description": "Last-Event-ID is the end event of a finished job: "
                                                  "nothing more will come (EventSource stops reconnecting)"},
                                            **_ERRORS},
            summary="Server-sent events: progress and status until the job ends")
async def calibration_events(job_id: str, request: Request, settings: SettingsDep, principal: ReadKey,
                             last_event_id: Annotated[str | None, Header(max_length=40, description=(
                                 "the id of the last event received: the stream resumes after it"))] = None,
                             ) -> Response:
    """Events: ``status`` (first event of a connection, and state changes),
    ``progress`` (stage/done/total changed), both with the job snapshot as
    data; a final ``end`` event with the full job once it is terminal.
    Comments keep idle connections alive. Event ids are the same on every
    connection (:func:`event_id`; the end event's is its snapshot's + 1):
    with ``Last-Event-ID`` (browsers send it when they reconnect) only
    later events are sent, and a job already past the end answers 204."""
    conn = connect(settings.db_url)
    try:
        first = await run_in_threadpool(get_job, conn, job_id)
    except BaseException:
        conn.close()
        raise
    if first is None or not principal.can_see(first):
        conn.close()
        raise not_found("calibration", job_id)
    after = _last_event_id(last_event_id)
    if first.terminal and after is not None and after >= event_id(first) + 1:
        conn.close()
        return Response(status_code=204)

    async def stream() -> AsyncIterator[str]:
        try:
            yield "retry: 2000\n\n"
            last: dict | None = None
            last_id = after if after is not None else -1
            last_sent = time.monotonic()
            job = first
            while True:
                snap = job_snapshot(job)
                sid = max(event_id(job), last_id + 1) if last is not None else event_id(job)
                if snap != last and sid > last_id:
                    kind = "status" if last is None or last["status"] != snap["status"] else "progress"
                    yield f"id: {sid}\nevent: {kind}\ndata: {json.dumps(snap)}\n\n"
                    last, last_id, last_sent = snap, sid, time.monotonic()
                if job.terminal:
                    end_id = max(event_id(job) + 1, last_id + 1) if last is not None else event_id(job) + 1
                    if end_id > last_id:
                        full = await run_in_threadpool(job_view, conn, job)
                        yield f"id: {end_id}\nevent: end\ndata: {json.dumps(full)}\n\n"
                    return
                if time.monotonic() - last_sent > settings.sse_keepalive_seconds:
                    yield ": keep-alive\n\n"
                    last_sent = time.monotonic()
                await anyio.sleep(settings.sse_poll_seconds)
                if await request.is_disconnected():
                    return
                job = await run_in_threadpool(get_job, conn, job_id)
                if job is None:  # deleted meanwhile
                    return
        finally:
            conn.close()

    return StreamingResponse(stream(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})
